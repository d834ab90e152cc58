//! Scene and data mutation test (issue 13, "keep it from coming back"):
//! seeded mutations of the example scenes (deleted and duplicated keys and
//! tables, wrong types, extreme and non-finite values, huge counts,
//! truncated and non-UTF-8 files) and of the LTV example's `.npz` (truncated,
//! corrupted bytes, crafted NPY headers, zip members declaring huge sizes).
//! Every case runs in a child process with a timeout and must end in a
//! successful run, a scene error (exit 2) naming `file:line: field`, or a
//! failed simulation (exit 1) with a message — never a panic, an abort, a
//! signal or a hang. Mechanism scenes run `flexplant simulate`; LTV scenes
//! run in a child of this test binary (`mutant_worker`), which builds the
//! plant, initialises it and takes ten steps.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Cases per mechanism example and for the LTV example (fixed budget).
const MECHANISM_CASES: usize = 400;
const LTV_CASES: usize = 160;
const TIMEOUT: Duration = Duration::from_secs(30);

/// xorshift64*: a seeded, dependency-free generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
}

const VALUES: &[&str] = &[
    "0",
    "-1",
    "0.0",
    "-0.0",
    "1e300",
    "-1e300",
    "1e-300",
    "nan",
    "inf",
    "-inf",
    "1e6",
    "1000000",
    "1000",
    "9223372036854775807",
    "-9223372036854775808",
    "\"text\"",
    "true",
    "[1.0, 2.0, 3.0]",
    "[]",
    "[nan, 0.0]",
    "{ a = 1 }",
    "\"\"",
    "1e-9",
    "[\"x\", \"y\"]",
];

/// One text mutation of `base`; returns (bytes, what was done).
fn mutate(rng: &mut Rng, base: &str) -> (Vec<u8>, String) {
    let lines: Vec<&str> = base.lines().collect();
    let keys: Vec<usize> = (0..lines.len())
        .filter(|&i| {
            let l = lines[i].trim_start();
            !l.starts_with('#') && !l.starts_with('[') && l.contains('=')
        })
        .collect();
    let headers: Vec<usize> = (0..lines.len())
        .filter(|&i| lines[i].trim_start().starts_with('['))
        .collect();
    let join = |v: Vec<String>| (v.join("\n") + "\n").into_bytes();
    let owned = || lines.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    match rng.below(8) {
        0 => {
            let k = *rng.pick(&keys);
            let mut v = owned();
            let what = format!("deleted line {}: {}", k + 1, v[k]);
            v.remove(k);
            (join(v), what)
        }
        1 => {
            let k = *rng.pick(&keys);
            let mut v = owned();
            let what = format!("duplicated line {}: {}", k + 1, v[k]);
            v.insert(k, v[k].clone());
            (join(v), what)
        }
        2..=4 => {
            let k = *rng.pick(&keys);
            let mut v = owned();
            let key = v[k].split('=').next().unwrap().to_string();
            let val = rng.pick(VALUES);
            v[k] = format!("{key}= {val}");
            let what = format!("line {}: {}", k + 1, v[k]);
            (join(v), what)
        }
        5 => {
            let k = *rng.pick(&headers);
            let mut v = owned();
            let what = if rng.below(2) == 0 {
                let w = format!("deleted header line {}: {}", k + 1, v[k]);
                v.remove(k);
                w
            } else {
                let w = format!("duplicated header line {}: {}", k + 1, v[k]);
                v.insert(k, v[k].clone());
                w
            };
            (join(v), what)
        }
        6 => {
            let n = rng.below(base.len());
            (
                base.as_bytes()[..n].to_vec(),
                format!("truncated at byte {n}"),
            )
        }
        _ => {
            let mut b = base.as_bytes().to_vec();
            let at = rng.below(b.len());
            let byte = *rng.pick(&[0xffu8, 0xc3, 0x80, 0xfe, 0x00]);
            b.insert(at, byte);
            (b, format!("byte 0x{byte:02x} inserted at {at}"))
        }
    }
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flexplant-mutation-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run `cmd` with a timeout: (exit code, stderr); a signal or a hang fails
/// the test with `what`.
fn run(mut cmd: Command, what: &str) -> (i32, String) {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > TIMEOUT {
            child.kill().ok();
            child.wait().ok();
            panic!("{what}: no answer within {TIMEOUT:?} (a hang)");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut err = String::new();
    use std::io::Read;
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    match status.code() {
        Some(c) => (c, err),
        None => panic!("{what}: killed by a signal (abort?): {status:?}\n{err}"),
    }
}

/// The outcome of one case is clean: success, a scene error naming
/// `file:line: field`, or a failed run with a message; never a panic.
fn check(code: i32, err: &str, scene: &Path, what: &str) {
    assert!(
        !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
        "{what}: panic\n{err}"
    );
    match code {
        0 => {}
        2 => {
            let file = scene.display().to_string();
            let located = err.lines().any(|l| {
                l.strip_prefix(&file)
                    .and_then(|r| r.strip_prefix(':'))
                    .and_then(|r| r.split(':').next())
                    .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
            });
            assert!(located, "{what}: scene error without file:line\n{err}");
            let pure_utf8_error = err.contains("UTF-8");
            assert!(
                pure_utf8_error || err.contains(": field `"),
                "{what}: scene error without a field\n{err}"
            );
        }
        1 => {
            assert!(
                err.contains("flexplant: "),
                "{what}: exit 1 without a message\n{err}"
            );
            if std::env::var_os("FLEXPLANT_MUTATION_VERBOSE").is_some() {
                eprintln!("{what}: {err}");
            }
        }
        c => panic!("{what}: exit code {c}\n{err}"),
    }
}

/// The example with a short run (the mutation, not the physics, is tested).
fn example(name: &str, t_end: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("examples/{name}/scene.toml"));
    let text = std::fs::read_to_string(p).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("t_end = "))
        .unwrap()
        .to_string();
    text.replace(&line, &format!("t_end = {t_end}"))
}

#[test]
fn mutated_mechanism_scenes_give_a_clean_error_or_a_run() {
    let d = scratch("mech");
    let mut rng = Rng(0x5eed_0013);
    let mut outcomes = [0usize; 3];
    for (name, t_end) in [("one_link", "0.05"), ("two_link_planar", "0.02")] {
        let base = example(name, t_end);
        for case in 0..MECHANISM_CASES {
            let (bytes, what) = mutate(&mut rng, &base);
            let scene = d.join(format!("{name}-{case}.toml"));
            std::fs::write(&scene, &bytes).unwrap();
            let fidelity = if case % 2 == 0 {
                "nonlinear"
            } else {
                "perturbation"
            };
            let mut cmd = Command::new(env!("CARGO_BIN_EXE_flexplant"));
            cmd.args(["simulate", scene.to_str().unwrap(), "--fidelity", fidelity])
                .args(["--out", "-", "--quiet"]);
            let what = format!("{name} case {case} ({fidelity}): {what}");
            let (code, err) = run(cmd, &what);
            check(code, &err, &scene, &what);
            outcomes[code as usize] += 1;
            std::fs::remove_file(&scene).ok();
        }
    }
    std::fs::remove_dir_all(&d).ok();
    eprintln!(
        "mechanism mutants: {} ran, {} failed runs, {} scene errors",
        outcomes[0], outcomes[1], outcomes[2]
    );
    assert!(outcomes[0] > 0 && outcomes[2] > 0, "{outcomes:?}");
}

/// An NPY member with `header` and `body`.
fn npy(header: &str, body: &[u8]) -> Vec<u8> {
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(body);
    out
}

/// A zip (stored) holding `members`.
fn zip_of(members: &[(&str, Vec<u8>)]) -> Vec<u8> {
    let mut z = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for (name, bytes) in members {
        z.start_file(
            *name,
            zip::write::SimpleFileOptions::default()
                .compression_method(zip::CompressionMethod::Stored),
        )
        .unwrap();
        z.write_all(bytes).unwrap();
    }
    z.finish().unwrap().into_inner()
}

/// One mutation of the `.npz` bytes.
fn mutate_npz(
    rng: &mut Rng,
    base: &[u8],
    arrays: &std::collections::BTreeMap<String, flexplant::npz::NpyArray>,
) -> (Vec<u8>, String) {
    let crafted_shapes = [
        "(4294967296, 4294967296)",
        "(18446744073709551615,)",
        "(3, 6148914691236517206)",
        "(100000000, 100000000, 100000000)",
        "(-1,)",
        "(2, 2, 2, 2, 2, 2, 2, 2)",
        "()",
        "(0,)",
    ];
    match rng.below(4) {
        0 => {
            let n = rng.below(base.len());
            (base[..n].to_vec(), format!("npz truncated at byte {n}"))
        }
        1 => {
            let mut b = base.to_vec();
            for _ in 0..1 + rng.below(8) {
                let at = rng.below(b.len());
                b[at] = rng.next() as u8;
            }
            (b, "npz bytes corrupted".to_string())
        }
        2 => {
            // one array replaced by a crafted header
            let names: Vec<&String> = arrays.keys().collect();
            let victim = rng.pick(&names).to_string();
            let shape = rng.pick(&crafted_shapes);
            let descr = rng.pick(&["<f8", "<c16", "|O", "<f4", ">i8"]);
            let fortran = rng.pick(&["False", "True"]);
            let header =
                format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape}, }}\n");
            let mut members: Vec<(&str, Vec<u8>)> = Vec::new();
            let owned: Vec<(String, Vec<u8>)> = arrays
                .iter()
                .map(|(k, a)| {
                    let bytes = if *k == victim {
                        npy(&header, &vec![0u8; 8 * rng.below(5)])
                    } else {
                        flexplant::npz::npy_bytes(a)
                    };
                    (format!("{k}.npy"), bytes)
                })
                .collect();
            for (k, b) in &owned {
                members.push((k.as_str(), b.clone()));
            }
            (
                zip_of(&members),
                format!("array `{victim}`: header {header}"),
            )
        }
        _ => {
            // every size field of the archive set to 4 GB - 1
            let mut b = base.to_vec();
            for i in 0..b.len().saturating_sub(30) {
                let off = match b[i..i + 4] {
                    [0x50, 0x4b, 0x03, 0x04] => 22,
                    [0x50, 0x4b, 0x01, 0x02] => 24,
                    _ => continue,
                };
                b[i + off..i + off + 4].copy_from_slice(&u32::MAX.to_le_bytes());
            }
            (b, "zip members declaring 4 GB".to_string())
        }
    }
}

#[test]
fn mutated_ltv_scenes_and_npz_data_give_a_clean_error_or_a_run() {
    let d = scratch("ltv");
    let ex = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/ltv_oscillator");
    let base_scene = std::fs::read_to_string(ex.join("scene.toml")).unwrap();
    let base_npz = std::fs::read(ex.join("oscillator.npz")).unwrap();
    let arrays = flexplant::npz::read_npz(&ex.join("oscillator.npz")).unwrap();
    let mut rng = Rng(0x5eed_1313);
    let mut outcomes = [0usize; 3];
    for case in 0..LTV_CASES {
        let (scene_bytes, npz_bytes, what) = if case % 2 == 0 {
            let (s, w) = mutate(&mut rng, &base_scene);
            (s, base_npz.clone(), w)
        } else {
            let (n, w) = mutate_npz(&mut rng, &base_npz, &arrays);
            (base_scene.clone().into_bytes(), n, w)
        };
        let dir = d.join(format!("case{case}"));
        std::fs::create_dir_all(&dir).unwrap();
        let scene = dir.join("scene.toml");
        std::fs::write(&scene, scene_bytes).unwrap();
        std::fs::write(dir.join("oscillator.npz"), npz_bytes).unwrap();
        let mut cmd = Command::new(std::env::current_exe().unwrap());
        cmd.args([
            "--exact",
            "mutant_worker",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env("FLEXPLANT_MUTANT_SCENE", &scene);
        let what = format!("ltv case {case}: {what}");
        let (code, err) = run(cmd, &what);
        check(code, &err, &scene, &what);
        outcomes[code as usize] += 1;
        std::fs::remove_dir_all(&dir).ok();
    }
    std::fs::remove_dir_all(&d).ok();
    eprintln!(
        "ltv mutants: {} ran, {} failed runs, {} scene errors",
        outcomes[0], outcomes[1], outcomes[2]
    );
    assert!(outcomes[0] > 0 && outcomes[2] > 0, "{outcomes:?}");
}

/// Child of the LTV case: build the plant of `$FLEXPLANT_MUTANT_SCENE`,
/// initialise it and take ten steps; exit 0 (ran), 2 (scene error, printed)
/// or 1 (the plant refused, printed). Without the variable: nothing.
#[test]
fn mutant_worker() {
    let Some(path) = std::env::var_os("FLEXPLANT_MUTANT_SCENE") else {
        return;
    };
    use flexplant::plant::NoLog;
    let scene = match flexplant::scene::Scene::load(Path::new(&path))
        .and_then(|s| flexplant::scene::build_plant(&s))
    {
        Ok(m) => m,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2)
        }
    };
    let mut values: Vec<f64> = scene
        .description()
        .variables
        .iter()
        .map(|v| v.start.unwrap_or(0.0))
        .collect();
    let mut inst = scene.instantiate();
    inst.set_experiment(0.0, None);
    if let Err(e) = inst.initialize(0.0, &mut values) {
        eprintln!("flexplant: {e}");
        std::process::exit(1)
    }
    for k in 0..10 {
        if let Err(e) = inst.do_step(k as f64 * 0.01, 0.01, &mut values, &mut NoLog) {
            eprintln!("flexplant: {e:?}");
            std::process::exit(1)
        }
    }
    std::process::exit(0)
}
