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
    let chunk = n.div_ceil(threads);
    let ranges = (0..threads).map(|k| (k * chunk).min(n)..((k + 1) * chunk).min(n));
    let parts = run_chunks(ranges.collect(), run, panicked);
    let mut out = Vec::with_capacity(n);
    for p in parts {
        out.extend(p?);
    }
    Ok(out)
}

/// [`map_chunks`] into buffers the caller allocated once: for every i in
/// 0..n, f(s, i, outs_i) where outs_i[o] is item i's part, `lens[o]` values,
/// of `outs[o]` (n·lens[o] values long), in up to `threads` contiguous chunks
/// on scoped threads, each chunk with its own workspace s = init() (one
/// chunk: on the calling thread). Nothing is allocated per item and nothing
/// is copied afterwards. Returns the chunks' workspaces in chunk order (for
/// reductions over the items). Contract, errors and panics as
/// [`map_chunks`]: the first error in index order is returned (the items
/// after it in its chunk are left as they were).
pub fn fill_chunks<S, E, const K: usize>(
    n: usize,
    threads: usize,
    outs: [&mut [f64]; K],
    lens: [usize; K],
    init: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, usize, [&mut [f64]; K]) -> Result<(), E> + Sync,
    panicked: impl Fn() -> E,
) -> Result<Vec<S>, E>
where
    S: Send,
    E: Send,
{
    for (out, &len) in outs.iter().zip(&lens) {
        assert_eq!(
            out.len(),
            n * len,
            "fill_chunks: an output of another length"
        );
    }
    let threads = threads.clamp(1, n.max(1));
    let chunk = n.div_ceil(threads).max(1);
    let run = |(start, items, mut piece): (usize, usize, [&mut [f64]; K])| -> Result<S, E> {
        let mut s = init();
        let mut parts: [_; K] =
            std::array::from_fn(|o| std::mem::take(&mut piece[o]).chunks_exact_mut(lens[o].max(1)));
        for j in 0..items {
            let item: [&mut [f64]; K] = std::array::from_fn(|o| {
                if lens[o] == 0 {
                    &mut [][..]
                } else {
                    parts[o].next().expect("an item's part")
                }
            });
            f(&mut s, start + j, item)?;
        }
        Ok(s)
    };
    // each chunk's first item, item count and parts of the outputs
    let mut rest = outs;
    let mut pieces = Vec::with_capacity(threads);
    for c in 0..threads {
        let items = ((c + 1) * chunk).min(n).saturating_sub(c * chunk);
        let piece: [&mut [f64]; K] = std::array::from_fn(|o| {
            let (a, b) = std::mem::take(&mut rest[o]).split_at_mut(items * lens[o]);
            rest[o] = b;
            a
        });
        pieces.push(((c * chunk).min(n), items, piece));
    }
    run_chunks(pieces, run, panicked).into_iter().collect()
}

/// `run` of every chunk in order: one chunk on the calling thread, more on
/// scoped threads, one each; a panic in `run` is `Err(panicked())` either
/// way (it does not unwind through the caller, who may hold a lock).
fn run_chunks<P: Send, R: Send, E: Send>(
    mut chunks: Vec<P>,
    run: impl Fn(P) -> Result<R, E> + Sync,
    panicked: impl Fn() -> E,
) -> Vec<Result<R, E>> {
    if chunks.len() == 1 {
        let chunk = chunks.pop().expect("one chunk");
        let once = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(chunk)));
        return vec![once.unwrap_or_else(|_| Err(panicked()))];
    }
    std::thread::scope(|scope| {
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|chunk| {
                let run = &run;
                scope.spawn(move || run(chunk))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Err(panicked())))
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::{fill_chunks, map_chunks};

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

    #[test]
    fn filled_chunks_equal_the_mapped_items_for_every_thread_count_and_report_the_first_error() {
        let item = |i: usize| [(i as f64).sqrt().sin(), i as f64, -(i as f64)];
        let f = |s: &mut usize, i: usize, [a, b]: [&mut [f64]; 2]| -> Result<(), usize> {
            *s += 1;
            if i == 13 || i == 29 {
                return Err(i);
            }
            let v = item(i);
            a.copy_from_slice(&v[..2]);
            b[0] = v[2];
            Ok(())
        };
        let ok = |s: &mut usize, i: usize, out: [&mut [f64]; 2]| {
            let _ = f(s, i, out);
            Ok::<(), usize>(())
        };
        for threads in [1, 2, 3, 5, 40, 64] {
            let (mut a, mut b) = (vec![f64::NAN; 80], vec![f64::NAN; 40]);
            let counts = fill_chunks(
                40,
                threads,
                [&mut a, &mut b],
                [2, 1],
                || 0,
                ok,
                || usize::MAX,
            )
            .unwrap();
            assert_eq!(counts.iter().sum::<usize>(), 40, "{threads} threads");
            for i in 0..40 {
                if i == 13 || i == 29 {
                    assert!(a[2 * i].is_nan() && b[i].is_nan());
                } else {
                    let v = item(i);
                    assert_eq!(
                        [a[2 * i], a[2 * i + 1], b[i]],
                        v,
                        "{threads} threads, item {i}"
                    );
                }
            }
            let (mut a, mut b) = (vec![0.0; 80], vec![0.0; 40]);
            let r = fill_chunks(
                40,
                threads,
                [&mut a, &mut b],
                [2, 1],
                || 0,
                f,
                || usize::MAX,
            );
            assert_eq!(r.err(), Some(13));
        }
        let r = fill_chunks(
            0,
            4,
            [&mut [][..]],
            [3],
            || 0,
            |_, _, _| Ok::<(), ()>(()),
            || (),
        );
        assert_eq!(r.map(|s: Vec<i32>| s.len()), Ok(1));
        let panics = |_: &mut (), i: usize, _: [&mut [f64]; 1]| -> Result<(), &str> {
            assert!(i != 7, "item 7");
            Ok(())
        };
        for threads in [1, 2, 3] {
            let mut a = vec![0.0; 10];
            let r = fill_chunks(10, threads, [&mut a], [1], || (), panics, || "panicked");
            assert_eq!(r.err(), Some("panicked"));
        }
    }
}
