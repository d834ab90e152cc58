//! Deterministic data parallelism on scoped threads (std only).

/// Worker threads for data-parallel set-up work: the machine's available
/// parallelism, at most 8.
pub fn default_threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(8)
}

/// [f(s, i) for i in 0..n] in order, computed in up to `threads` contiguous
/// chunks on scoped threads, each chunk with its own workspace s = init()
/// (one chunk: on the calling thread). Contract: when f(s, i) depends on i
/// only (not on what s went through before), the result is the same bit for
/// bit for every `threads`. The first error in index order is returned; a
/// panic in `init` or `f` is reported as `panicked()` for every `threads`
/// (also on the calling thread: it does not unwind through the caller, who
/// may hold a lock).
pub fn map_chunks<S, T, E>(
    n: usize,
    threads: usize,
    init: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, usize) -> Result<T, E> + Sync,
    panicked: impl Fn() -> E,
) -> Result<Vec<T>, E>
where
    T: Send,
    E: Send,
{
    let run = |range: std::ops::Range<usize>| -> Result<Vec<T>, E> {
        let mut s = init();
        range.map(|i| f(&mut s, i)).collect()
    };
    let threads = threads.clamp(1, n.max(1));
    if threads == 1 {
        return std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(0..n)))
            .unwrap_or_else(|_| Err(panicked()));
    }
    let chunk = n.div_ceil(threads);
    let parts: Vec<Result<Vec<T>, E>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|k| {
                let range = (k * chunk).min(n)..((k + 1) * chunk).min(n);
                let run = &run;
                scope.spawn(move || run(range))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Err(panicked())))
            .collect()
    });
    let mut out = Vec::with_capacity(n);
    for p in parts {
        out.extend(p?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::map_chunks;

    #[test]
    fn chunked_map_is_in_order_for_every_thread_count_and_reports_the_first_error() {
        let f = |s: &mut u64, i: usize| -> Result<f64, usize> {
            *s += 1; // workspace state must not matter
            if i == 13 || i == 29 {
                Err(i)
            } else {
                Ok((i as f64).sqrt().sin())
            }
        };
        let ok = |s: &mut u64, i: usize| f(s, i).or(Ok::<f64, usize>(-1.0));
        let serial = map_chunks(40, 1, || 0u64, ok, || usize::MAX).unwrap();
        assert_eq!(serial.len(), 40);
        for threads in [2, 3, 5, 40, 64] {
            let par = map_chunks(40, threads, || 0u64, ok, || usize::MAX).unwrap();
            assert!(par
                .iter()
                .zip(&serial)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
            assert_eq!(map_chunks(40, threads, || 0u64, f, || usize::MAX), Err(13));
        }
        assert_eq!(map_chunks(0, 4, || 0u64, f, || usize::MAX), Ok(vec![]));
    }

    #[test]
    fn a_panic_is_reported_as_an_error_for_every_thread_count() {
        let f = |_: &mut (), i: usize| -> Result<usize, &str> {
            if i == 7 {
                panic!("element 7");
            }
            Ok(i)
        };
        for threads in [1, 2, 3] {
            assert_eq!(
                map_chunks(10, threads, || (), f, || "panicked"),
                Err("panicked")
            );
        }
    }
}
