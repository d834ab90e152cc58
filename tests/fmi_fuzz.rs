//! A seeded random FMI call-sequence fuzzer against the built
//! `libflexplant.so` (through `dlopen`, `fmi_support`), with an oracle for the
//! FMI 2.0 co-simulation state machine.
//!
//! Targets: the LTV oscillator of `fmi_support`, the shortened one_link beam
//! in every fidelity, and the example scenes (`examples/*/scene.toml`, the
//! spatial arm `examples/arm3d` included) in every fidelity. A sequence instantiates one FMU (logging on or off at
//! random), runs a canonical start (random admissible parameters, setup,
//! initialisation, a few steps, recorded), then random calls of all kinds:
//! well-formed and malformed steps (wrong communication point, zero, tiny,
//! negative, huge and non-finite step sizes), sets of any parameter or input
//! with ordinary and hostile values, gets, FMU states (get/set/free,
//! serialise/deserialise, also corrupted bytes), Reset, Terminate, status
//! queries, CancelStep, SetDebugLogging.
//!
//! The oracle checks after every call:
//! - the status is one the standard allows for the call in the oracle's state
//!   (an illegal call is fmi2Error; fmi2Fatal and fmi2Pending never occur);
//! - the oracle's state follows the standard's transitions (DoStep OK →
//!   StepComplete, Discard → StepFailed, Error → Error, Reset → Instantiated);
//! - every fmi2Discard/fmi2Error came with a logged reason, also with logging
//!   off;
//! - after fmi2DoStep = OK every Real output is finite, after fmi2Discard too,
//!   and fmi2LastSuccessfulTime lies in [tc, tc + h];
//! - rollback (fmi2SetFMUstate), serialise/deserialise and Reset + the same
//!   calls reproduce the outputs bit for bit;
//! - no call takes longer than [`SLOW_CALL`].
//!
//! Every target runs in a child process (this test binary re-executed on the
//! ignored `fuzz_child`), so an abort or a signal is caught and reported with
//! its seed, and a hang is killed after [`child_timeout`]. Budget:
//! `FLEXPLANT_FUZZ_SEQUENCES` sequences per target (default
//! [`default_sequences`]), seeds from `FLEXPLANT_FUZZ_SEED` (default 1); the
//! long run: `FLEXPLANT_FUZZ_SEQUENCES=2000 cargo test --release --test
//! fmi_fuzz -- --nocapture`.

mod fmi_support;
use fmi_support::*;

use model_description::{Causality, Kind, Variability};
use std::ffi::{c_char, c_int, c_void};
use std::path::PathBuf;
use std::ptr::null_mut;
use std::time::{Duration, Instant};

/// Sequences per target by default (the CI budget: about 30 s on a loaded
/// 2-core machine); the example scenes initialise over their full horizon
/// and cost the most.
fn default_sequences(target: &str) -> u64 {
    match target {
        "ltv_osc" | "ltv_oscillator" => 1500,
        "one_link_short" => 600,
        // every sequence sets up the spatial arm's tables (~0.8 s)
        "arm3d" => 10,
        _ => 60,
    }
}
const CALLS_PER_SEQUENCE: usize = 60;
const SLOW_CALL: Duration = Duration::from_secs(20);
/// The time limit of a child running `n` sequences (a hang is reported).
fn child_timeout(n: u64) -> Duration {
    Duration::from_secs(300 + 2 * n)
}

/// Deterministic xorshift64*.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    fn u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.u64() % n as u64) as usize
    }
    fn chance(&mut self, p: f64) -> bool {
        (self.u64() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }
    fn pick<T: Copy>(&mut self, v: &[T]) -> T {
        v[self.below(v.len())]
    }
}

/// The co-simulation states of the standard (§4.2.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum St {
    Instantiated,
    Init,
    Complete,
    Failed,
    Terminated,
    Error,
}

/// Whether the standard allows function `f` in state `s` (transcribed from
/// the table of FMI 2.0 §4.2.4, independently of the FMU's own table; Set*
/// in Instantiated is allowed for inputs too, a documented leniency).
fn allowed(f: &str, s: St) -> bool {
    use St::*;
    match f {
        "SetDebugLogging"
        | "Reset"
        | "GetFMUstate"
        | "SetFMUstate"
        | "FreeFMUstate"
        | "SerializeFMUstate"
        | "DeSerializeFMUstate" => true,
        "SetupExperiment" | "EnterInitializationMode" => s == Instantiated,
        "ExitInitializationMode" => s == Init,
        "Terminate" => matches!(s, Complete | Failed),
        "GetReal" => s != Instantiated,
        "SetReal" | "SetInteger" => matches!(s, Instantiated | Init | Complete),
        "DoStep" => s == Complete,
        "CancelStep" => false,
        "GetStatus" => matches!(s, Complete | Failed | Terminated),
        _ => unreachable!("{f}"),
    }
}

/// One target: an unzipped FMU and the fidelities to run it in.
struct Target {
    name: String,
    u: Unzipped,
    fidelities: Vec<c_int>,
}

fn target(name: &str) -> Target {
    let dir = scratch("fuzz").join(name);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let (u, mech) = match name {
        "ltv_osc" => {
            let src = dir.join("src");
            std::fs::create_dir_all(&src).unwrap();
            write_osc_npz(&src.join("osc.npz"));
            let u = Unzipped::write(&dir, LTV_SCENE, &[("osc.npz".into(), src.join("osc.npz"))]);
            (u, false)
        }
        "one_link_short" => (Unzipped::write(&dir, &one_link_scene(), &[]), true),
        ex => {
            let scene = root.join("examples").join(ex).join("scene.toml");
            let u = Unzipped::of_scene(&dir, &scene);
            let mech = u.desc.value_reference("fidelity").is_some();
            (u, mech)
        }
    };
    Target {
        name: name.to_string(),
        u,
        fidelities: if mech { vec![1, 2, 3] } else { vec![0] },
    }
}

const TARGETS: [&str; 6] = [
    "ltv_osc",
    "one_link_short",
    "ltv_oscillator",
    "one_link",
    "two_link_planar",
    "arm3d",
];

/// A failure found by the oracle.
type Finding = String;

/// Calls made and statuses returned, per status 0..=4 (for the summary).
static COUNTS: std::sync::Mutex<[u64; 5]> = std::sync::Mutex::new([0; 5]);

/// One fuzzed instance and the oracle's view of it.
struct Run<'a> {
    f: Fmu<'a>,
    st: St,
    /// next expected communication point [s]
    time: f64,
    stop: Option<f64>,
    /// the canonical start: parameter sets and the recorded outputs
    start_sets: Vec<(u32, f64)>,
    start_record: Vec<Vec<u64>>,
    h: f64,
    trace: Vec<String>,
    findings: Vec<Finding>,
}

impl<'a> Run<'a> {
    fn check(&mut self, call: &str, status: Status, t0: Instant) {
        let el = t0.elapsed();
        self.trace.push(format!("{call} -> {status}"));
        if let Ok(mut c) = COUNTS.lock() {
            c[status.clamp(0, 4) as usize] += 1;
        }
        if el > SLOW_CALL {
            self.fail(format!("{call} took {el:?}"));
        }
        if !(0..=3).contains(&status) {
            self.fail(format!("{call} returned status {status}"));
        }
        if status == DISCARD || status == ERROR {
            let logged = self.f.lines.lock().unwrap().iter().any(|l| l.0 == status);
            if !logged {
                self.fail(format!("{call} returned {status} without a logged reason"));
            }
        }
        self.f.lines.lock().unwrap().clear();
    }

    fn fail(&mut self, what: String) {
        let tail: Vec<&String> = self.trace.iter().rev().take(12).collect();
        self.findings
            .push(format!("{what}; last calls (newest first): {tail:?}"));
    }

    /// The call `name` with `body`, checked against the state table; returns
    /// the status (the oracle moves to Error on fmi2Error).
    fn call(&mut self, name: &str, desc: String, body: impl FnOnce(Comp) -> Status) -> Status {
        let t0 = Instant::now();
        let s = body(self.f.c);
        self.check(&desc, s, t0);
        if !allowed(name, self.st) && s != ERROR {
            self.fail(format!(
                "{desc} in state {:?} must be an illegal call (fmi2Error) but returned {s}",
                self.st
            ));
        }
        if s == ERROR {
            self.st = St::Error;
        }
        s
    }

    /// Every Real output (bits); checks finiteness when `finite`.
    fn outputs(&mut self, finite: bool, why: &str) -> Vec<u64> {
        let a = api();
        let mut out = Vec::new();
        for (vr, v) in self.f.u.desc.variables.iter().enumerate() {
            if v.causality != Causality::Output || v.kind != Kind::Real {
                continue;
            }
            let mut x = f64::NAN;
            let vr = vr as Vr;
            let s = unsafe { (a.fmi2GetReal)(self.f.c, &vr, 1, &mut x) };
            if s != OK {
                self.fail(format!("GetReal({}) = {s} {why}", v.name));
            }
            if finite && !x.is_finite() {
                self.fail(format!("output {} = {x} {why}", v.name));
            }
            out.push(x.to_bits());
        }
        self.f.lines.lock().unwrap().clear();
        out
    }

    fn set_real(&mut self, vr: u32, x: f64) -> Status {
        let name = self.f.u.desc.variables[vr as usize].name.clone();
        self.call("SetReal", format!("SetReal({name} = {x})"), |c| unsafe {
            (api().fmi2SetReal)(c, &vr, 1, &x)
        })
    }

    fn do_step(&mut self, tc: f64, h: f64) -> Status {
        let st_before = self.st;
        let s = self.call("DoStep", format!("DoStep({tc}, {h})"), |c| unsafe {
            (api().fmi2DoStep)(c, tc, h, 1)
        });
        if st_before != St::Complete {
            return s;
        }
        let tol = 1e-9 * self.time.abs().max(1.0);
        let legal = (tc - self.time).abs() <= tol
            && h > 0.0
            && h.is_finite()
            && self
                .stop
                .is_none_or(|st| tc + h <= st + 1e-9 * st.abs().max(1.0));
        if !legal && s != ERROR {
            self.fail(format!(
                "illegal DoStep({tc}, {h}) at time {} returned {s}",
                self.time
            ));
        }
        match s {
            OK => {
                self.st = St::Complete;
                if tc + h != tc {
                    self.time = tc + h;
                }
                self.outputs(true, "after DoStep = OK");
            }
            DISCARD => {
                self.st = St::Failed;
                let mut t = f64::NAN;
                let r = unsafe { (api().fmi2GetRealStatus)(self.f.c, 2, &mut t) };
                if r != OK || !(t >= tc - tol && t <= tc + h + tol) {
                    self.fail(format!(
                        "after Discard of DoStep({tc}, {h}): lastSuccessfulTime = {t} (status {r})"
                    ));
                }
                let mut term = 0;
                let r = unsafe { (api().fmi2GetBooleanStatus)(self.f.c, 3, &mut term) };
                if r != OK || term != 1 {
                    self.fail(format!("after Discard: terminated = {term} (status {r})"));
                }
                self.outputs(true, "after DoStep = Discard");
            }
            _ => {}
        }
        s
    }

    /// Steps of `self.h` from the current time: the outputs after each and
    /// the statuses.
    fn record(&mut self, k: usize) -> Vec<Vec<u64>> {
        let mut rec = Vec::new();
        for _ in 0..k {
            if self.st != St::Complete {
                break;
            }
            let (t, h) = (self.time, self.h);
            let s = self.do_step(t, h);
            let mut o = self.outputs(false, "recording");
            o.push(s as u64);
            rec.push(o);
        }
        rec
    }
}

/// Admissible random parameter values set in Instantiated at the start.
fn start_sets(u: &Unzipped, fidelity: c_int, rng: &mut Rng) -> Vec<(u32, f64)> {
    let mut sets = Vec::new();
    if fidelity > 0 {
        sets.push((u.vr("fidelity"), fidelity as f64));
    }
    for (name, choices) in [
        ("maxStep", &[1e-3, 2e-3, 5e-3][..]),
        ("rhoInf", &[1.0, 0.8, 0.5][..]),
        ("maxDeviation", &[1.0, 0.01, 1e-6][..]),
        ("newtonTolerance", &[1e-9, 1e-4, 1e-12][..]),
        ("modeCorrection", &[1.0, 2.0, 3.0][..]),
    ] {
        if u.desc.value_reference(name).is_some() && rng.chance(0.5) {
            sets.push((u.vr(name), rng.pick(choices)));
        }
    }
    sets
}

fn set_any(r: &mut Run, vr: u32, x: f64) -> Status {
    let v = &r.f.u.desc.variables[vr as usize];
    match v.kind {
        Kind::Real => r.set_real(vr, x),
        _ => {
            let n = x as c_int;
            let name = v.name.clone();
            r.call(
                "SetInteger",
                format!("SetInteger({name} = {n})"),
                |c| unsafe {
                    if matches!(v.kind, Kind::Boolean) {
                        (api().fmi2SetBoolean)(c, &vr, 1, &n)
                    } else {
                        (api().fmi2SetInteger)(c, &vr, 1, &n)
                    }
                },
            )
        }
    }
}

/// The canonical start: setup [0, stop], the parameter sets, init, 3 steps.
fn canonical_start(r: &mut Run) {
    let sets = r.start_sets.clone();
    for (vr, x) in sets {
        set_any(r, vr, x);
    }
    let stop = r.f.u.desc.default_experiment.stop_time;
    r.stop = Some(stop);
    r.call("SetupExperiment", "SetupExperiment".into(), |c| unsafe {
        (api().fmi2SetupExperiment)(c, 0, 0.0, 0.0, 1, stop)
    });
    r.call("EnterInitializationMode", "EnterInit".into(), |c| unsafe {
        (api().fmi2EnterInitializationMode)(c)
    });
    if r.st != St::Error {
        r.st = St::Init;
    }
    let s = r.call("ExitInitializationMode", "ExitInit".into(), |c| unsafe {
        (api().fmi2ExitInitializationMode)(c)
    });
    if s == OK {
        r.st = St::Complete;
        r.time = 0.0;
    }
}

/// One sequence of `CALLS_PER_SEQUENCE` random calls on `t` with `seed`.
fn sequence(t: &Target, seed: u64) -> Vec<Finding> {
    let mut rng = Rng::new(seed);
    let fidelity = rng.pick(&t.fidelities);
    let logging = rng.chance(0.5);
    let u = &t.u;
    let de = u.desc.default_experiment;
    let h = de.step_size.unwrap_or(0.01).max(1e-3);
    let mut r = Run {
        f: Fmu::new(u, logging),
        st: St::Instantiated,
        time: 0.0,
        stop: Some(de.stop_time),
        start_sets: start_sets(u, fidelity, &mut rng),
        start_record: Vec::new(),
        h,
        trace: vec![format!(
            "seed {seed}, fidelity {fidelity}, logging {logging}"
        )],
        findings: Vec::new(),
    };
    canonical_start(&mut r);
    if r.st != St::Complete {
        r.fail("the canonical start did not initialise".into());
        return r.findings;
    }
    let mut rec = vec![r.outputs(true, "after initialisation")];
    rec.extend(r.record(3));
    r.start_record = rec;
    let tunable: Vec<u32> = u
        .desc
        .variables
        .iter()
        .enumerate()
        .filter(|(_, v)| {
            v.causality == Causality::Input
                || (v.causality == Causality::Parameter && v.variability == Variability::Tunable)
        })
        .map(|(i, _)| i as u32)
        .collect();
    let settable: Vec<u32> = u
        .desc
        .variables
        .iter()
        .enumerate()
        .filter(|(_, v)| matches!(v.causality, Causality::Input | Causality::Parameter))
        .map(|(i, _)| i as u32)
        .collect();
    let inputs: Vec<u32> = u
        .desc
        .variables
        .iter()
        .enumerate()
        .filter(|(_, v)| v.causality == Causality::Input)
        .map(|(i, _)| i as u32)
        .collect();
    let mut states: Vec<*mut c_void> = Vec::new();
    let a = api();
    for _ in 0..CALLS_PER_SEQUENCE {
        if r.findings.len() > 3 {
            break;
        }
        // mostly recover from Error (else everything after is illegal)
        let op = if r.st == St::Error && rng.chance(0.7) {
            13
        } else {
            rng.below(20)
        };
        match op {
            // ordinary steps dominate
            0..=6 => {
                let (tc, hh) = (r.time, r.h * rng.pick(&[1.0, 1.0, 0.5, 2.0, 0.37]));
                r.do_step(tc, hh);
            }
            7 => {
                let tc = r.time;
                let hh = rng.pick(&[0.0, -0.01, 1e-17, 5e-17, 1e3, f64::NAN, f64::INFINITY, 1e-7]);
                let tc = if rng.chance(0.2) { tc + 0.5 } else { tc };
                r.do_step(tc, hh);
            }
            8..=9 => {
                // an input (ordinary) or any tunable/settable value (hostile)
                let hostile = rng.chance(0.3);
                let vr = if !hostile && !inputs.is_empty() {
                    rng.pick(&inputs)
                } else if rng.chance(0.5) {
                    rng.pick(&tunable)
                } else {
                    rng.pick(&settable)
                };
                let x = if hostile {
                    rng.pick(&[
                        0.0,
                        -1.0,
                        1e-9,
                        1e9,
                        1e300,
                        f64::NAN,
                        f64::INFINITY,
                        2.0,
                        7.0,
                    ])
                } else {
                    rng.pick(&[0.0, 0.5, -0.5, 2.0, -3.0, 10.0])
                };
                set_any(&mut r, vr, x);
            }
            10 => {
                let fin = matches!(r.st, St::Complete | St::Failed);
                r.outputs(fin, "on a GetReal");
            }
            11 => {
                // rollback: get a state, step k, set it, step k again
                if r.st != St::Complete {
                    continue;
                }
                let mut s: *mut c_void = null_mut();
                let st = r.call("GetFMUstate", "GetFMUstate".into(), |c| unsafe {
                    (a.fmi2GetFMUstate)(c, &mut s)
                });
                if st != OK {
                    continue;
                }
                let (time, k) = (r.time, 1 + rng.below(4));
                let first = r.record(k);
                let st = r.call("SetFMUstate", "SetFMUstate".into(), |c| unsafe {
                    (a.fmi2SetFMUstate)(c, s)
                });
                if st == OK {
                    r.st = St::Complete;
                    r.time = time;
                    let again = r.record(k);
                    if again != first {
                        r.fail(format!(
                            "rollback to t = {time} s is not bit-exact ({k} steps)"
                        ));
                    }
                }
                states.push(s);
            }
            12 => {
                // serialise, corrupt or not, deserialise, set, compare
                if r.st != St::Complete {
                    continue;
                }
                let bytes = r.f.serialise();
                let (time, k) = (r.time, 1 + rng.below(3));
                let first = r.record(k);
                let mut b = bytes.clone();
                let corrupt = rng.chance(0.3);
                if corrupt {
                    let i = rng.below(b.len());
                    b[i] ^= 1 << rng.below(8);
                    if rng.chance(0.5) {
                        b.truncate(rng.below(b.len()));
                    }
                }
                let st = r.call("DeSerializeFMUstate", "Deserialise+Set".into(), |c| {
                    restore_into(c, &b)
                });
                if corrupt && st == OK && b != bytes {
                    r.fail("a corrupted state was accepted".into());
                }
                if st == OK {
                    r.st = St::Complete;
                    r.time = time;
                    let again = r.record(k);
                    if again != first {
                        r.fail(format!("serialised state at t = {time} s is not bit-exact"));
                    }
                }
            }
            13 => {
                // Reset and the canonical start again: bit-exact
                let st = r.call("Reset", "Reset".into(), |c| unsafe { (a.fmi2Reset)(c) });
                if st != OK {
                    r.fail(format!("Reset returned {st}"));
                    continue;
                }
                r.st = St::Instantiated;
                canonical_start(&mut r);
                if r.st == St::Complete {
                    let mut rec = vec![r.outputs(true, "after re-initialisation")];
                    rec.extend(r.record(3));
                    if rec != r.start_record {
                        r.fail("Reset + the same start is not bit-exact".into());
                    }
                }
            }
            14 => {
                let st = r.call("Terminate", "Terminate".into(), |c| unsafe {
                    (a.fmi2Terminate)(c)
                });
                if st == OK {
                    r.st = St::Terminated;
                }
            }
            15 => {
                let kind = rng.pick(&[0, 1, 2, 3, 7, -1]);
                let mut x = 0.0;
                let mut n: c_int = 0;
                let s = r.call("GetStatus", format!("GetRealStatus({kind})"), |c| unsafe {
                    (a.fmi2GetRealStatus)(c, kind, &mut x)
                });
                if s == OK && !x.is_finite() {
                    r.fail(format!("GetRealStatus({kind}) = {x}"));
                }
                r.call(
                    "GetStatus",
                    format!("GetBooleanStatus({kind})"),
                    |c| unsafe { (a.fmi2GetBooleanStatus)(c, kind, &mut n) },
                );
                r.call("GetStatus", format!("GetStatus({kind})"), |c| unsafe {
                    (a.fmi2GetStatus)(c, kind, &mut n)
                });
            }
            16 => {
                r.call("CancelStep", "CancelStep".into(), |c| unsafe {
                    (a.fmi2CancelStep)(c)
                });
            }
            17 => {
                let on = rng.chance(0.5) as c_int;
                r.call(
                    "SetDebugLogging",
                    format!("SetDebugLogging({on})"),
                    |c| unsafe { (a.fmi2SetDebugLogging)(c, on, 0, std::ptr::null()) },
                );
            }
            18 => {
                // free a state handed out earlier (or one twice)
                if let Some(mut s) = states.pop() {
                    r.call("FreeFMUstate", "FreeFMUstate".into(), |c| unsafe {
                        (a.fmi2FreeFMUstate)(c, &mut s)
                    });
                }
            }
            _ => {
                // the life cycle calls in whatever state we are
                let f = rng.pick(&[
                    "SetupExperiment",
                    "EnterInitializationMode",
                    "ExitInitializationMode",
                ]);
                let s = r.call(f, f.into(), |c| unsafe {
                    match f {
                        "SetupExperiment" => (a.fmi2SetupExperiment)(c, 0, 0.0, 0.0, 0, 0.0),
                        "EnterInitializationMode" => (a.fmi2EnterInitializationMode)(c),
                        _ => (a.fmi2ExitInitializationMode)(c),
                    }
                });
                if s == OK {
                    match f {
                        "EnterInitializationMode" => r.st = St::Init,
                        "ExitInitializationMode" => {
                            r.st = St::Complete;
                            r.time = 0.0;
                        }
                        _ => r.stop = None,
                    }
                }
            }
        }
    }
    for mut s in states {
        unsafe { (a.fmi2FreeFMUstate)(r.f.c, &mut s) };
    }
    r.findings
        .into_iter()
        .map(|m| format!("{} fidelity {}: {m}", t.name, fidelity))
        .collect()
}

/// Deserialise `b` into `c` and set it: the first non-OK status.
fn restore_into(c: Comp, b: &[u8]) -> Status {
    let a = api();
    unsafe {
        let mut s: *mut c_void = null_mut();
        let st = (a.fmi2DeSerializeFMUstate)(c, b.as_ptr() as *const c_char, b.len(), &mut s);
        if st != OK {
            return st;
        }
        let st = (a.fmi2SetFMUstate)(c, s);
        (a.fmi2FreeFMUstate)(c, &mut s);
        st
    }
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

#[test]
#[ignore = "child process of every_target_survives_random_call_sequences"]
fn fuzz_child() {
    let name = std::env::var("FLEXPLANT_FUZZ_TARGET").expect("child only");
    let n = env_u64("FLEXPLANT_FUZZ_SEQUENCES", default_sequences(&name));
    let seed0 = env_u64("FLEXPLANT_FUZZ_SEED", 1);
    let t = target(&name);
    let mut findings = Vec::new();
    let start = Instant::now();
    for k in 0..n {
        // distinct seeds per target
        let salt = name
            .bytes()
            .fold(0u64, |h, b| h.wrapping_mul(131).wrapping_add(b as u64));
        let seed = seed0.wrapping_add(k * 7919).wrapping_add(salt << 20);
        findings.extend(sequence(&t, seed));
    }
    let c = *COUNTS.lock().unwrap();
    println!(
        "\nFUZZ {name}: {n} sequences, {} calls (OK {}, Discard {}, Error {}) in {:.1} s, {} findings",
        c.iter().sum::<u64>(),
        c[0],
        c[2],
        c[3],
        start.elapsed().as_secs_f64(),
        findings.len()
    );
    for f in &findings {
        println!("FINDING {f}");
    }
}

#[test]
fn every_target_survives_random_call_sequences() {
    let exe = std::env::current_exe().unwrap();
    let mut report = Vec::new();
    let mut failed = false;
    for name in TARGETS {
        let start = Instant::now();
        let limit = child_timeout(env_u64("FLEXPLANT_FUZZ_SEQUENCES", default_sequences(name)));
        let mut child = std::process::Command::new(&exe)
            .args([
                "--ignored",
                "--exact",
                "fuzz_child",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("FLEXPLANT_FUZZ_TARGET", name)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break Some(s);
            }
            if start.elapsed() > limit {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let out = child.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let findings: Vec<&str> = stdout
            .lines()
            .filter(|l| l.starts_with("FINDING"))
            .collect();
        let summary = stdout
            .lines()
            .find(|l| l.starts_with("FUZZ"))
            .unwrap_or("no summary")
            .to_string();
        match status {
            None => {
                failed = true;
                report.push(format!("{name}: HANG (killed after {limit:?})"));
            }
            Some(s) if !s.success() => {
                failed = true;
                report.push(format!(
                    "{name}: child CRASHED ({s}); stderr tail: {}",
                    String::from_utf8_lossy(&out.stderr)
                        .lines()
                        .rev()
                        .take(15)
                        .collect::<Vec<_>>()
                        .join(" | ")
                ));
            }
            Some(_) => report.push(summary),
        }
        if !findings.is_empty() {
            failed = true;
            report.extend(findings.iter().take(20).map(|s| s.to_string()));
        }
    }
    for l in &report {
        println!("{l}");
    }
    assert!(!failed, "fuzzer findings:\n{}", report.join("\n"));
}
