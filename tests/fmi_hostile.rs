//! A hostile importer: loads the built `libflexplant.so` with `dlopen` and
//! drives it through the C ABI only, the way a careless or malicious master
//! would. Every abuse must get the documented status and a log line; nothing
//! may crash.
//!
//! Two plants, each written here as an unzipped FMU below
//! `<tmp>/flexplant-hostile-<pid>` (removed at exit): an LTV scene (one DOF,
//! M = 1, C = 0, K = ω² = 4, B = 1, Cy = 1, δq(0) = 1, so y = cos 2t +
//! (force response)) and the one_link spin-up beam (`kind = "mechanism"`,
//! shortened to 2 elements and 1 s). The checks of the FMI layer run once
//! per plant (`check::ltv`, `check::mechanism`); the stepping, parallel and
//! serialisation checks once per case (`ltv`, and the mechanism in the
//! `nonlinear`, `perturbation` and `ami` fidelities). Exact expected values
//! (the analytic oscillator) stay LTV-only; for every case the binary is
//! compared bit for bit with the plant stepped in process. Mechanism
//! instantiation is cheap (the tables are built at initialisation), so the
//! 1000 instantiate/free cycles run on both plants.
//!
//! The C API, the logger and the library path: `fmi_support`.

mod fmi_support;
use fmi_support::*;

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::path::PathBuf;
use std::ptr::{null, null_mut};
use std::sync::OnceLock;

/// `<tmp>/flexplant-hostile-<pid>`: every fixture of this process lives
/// below it; it is removed when the process exits (an `atexit` hook, since
/// the test harness runs no destructors of statics).
fn base_dir() -> &'static PathBuf {
    static D: OnceLock<PathBuf> = OnceLock::new();
    D.get_or_init(|| {
        extern "C" fn remove_base_dir() {
            let _ = std::fs::remove_dir_all(base_path());
        }
        let d = base_path();
        std::fs::create_dir_all(&d).unwrap();
        assert_eq!(unsafe { libc::atexit(remove_base_dir) }, 0);
        d
    })
}

fn base_path() -> PathBuf {
    std::env::temp_dir().join(format!("flexplant-hostile-{}", std::process::id()))
}

/// The plants the importer drives: the checks of the FMI layer (state
/// machine, arguments, GUID/URI, XML) run on each.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Plant {
    /// A 1-DOF LTV oscillator: M = 1, C = 0, K = ω² = 4, B = 1, Cy = 1,
    /// δq(0) = 1, so x = cos 2t + (force response).
    Ltv,
    /// The spin-up beam of `examples/one_link/scene.toml`, shortened (see
    /// [`one_link_scene`]).
    Mechanism,
}

/// A plant and the start values an importer sets before initialisation:
/// the stepping, parallel and serialisation checks run on each case.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Case {
    plant: Plant,
    /// `fidelity` enumeration item of the mechanism (1 nonlinear,
    /// 2 perturbation, 3 ami), set with fmi2SetInteger in Instantiated.
    fidelity: Option<c_int>,
}

const LTV: Case = Case {
    plant: Plant::Ltv,
    fidelity: None,
};
const NONLINEAR: Case = Case {
    plant: Plant::Mechanism,
    fidelity: Some(1),
};
const PERTURBATION: Case = Case {
    plant: Plant::Mechanism,
    fidelity: Some(2),
};
const AMI: Case = Case {
    plant: Plant::Mechanism,
    fidelity: Some(3),
};

/// Cases by name (the helper process of the cross-process check gets one
/// in `FLEXPLANT_CASE`).
const CASES: [(&str, Case); 4] = [
    ("ltv", LTV),
    ("nonlinear", NONLINEAR),
    ("perturbation", PERTURBATION),
    ("ami", AMI),
];

/// One `#[test]` per case: `check::case` runs `check(CASE)`; a case may
/// carry attributes in brackets (`nonlinear = NONLINEAR [ignore = "why"]`).
macro_rules! per_case {
    ($check:ident: $($name:ident = $case:ident $([$($attr:tt)*])?),+ $(,)?) => {
        mod $check {
            $(
                #[test]
                $(#[$($attr)*])?
                fn $name() {
                    super::$check(super::$case)
                }
            )+
        }
    };
}

/// [`per_case!`] for every case of [`CASES`].
macro_rules! per_every_case {
    ($check:ident) => {
        per_case!($check: ltv = LTV, nonlinear = NONLINEAR, perturbation = PERTURBATION, ami = AMI);
    };
}

/// One `#[test]` per plant: `check::plant` runs `check(Plant::...)`.
macro_rules! per_plant {
    ($check:ident) => {
        mod $check {
            #[test]
            fn ltv() {
                super::$check(super::Plant::Ltv)
            }
            #[test]
            fn mechanism() {
                super::$check(super::Plant::Mechanism)
            }
        }
    };
}

/// The unzipped FMU of one plant (modelDescription.xml + resources).
struct Fixture {
    /// the `resources` directory (with a space in its name)
    res: PathBuf,
    uri: CString,
    guid: CString,
    xml: String,
    /// value references by name, from the XML
    vr: std::collections::HashMap<String, Vr>,
    /// every output (name, value reference) of the XML
    outputs: Vec<(String, Vr)>,
    /// the Real input and output the checks drive and read
    input: &'static str,
    output: &'static str,
    /// input amplitude that visibly moves the output in 0.5 s
    input_scale: f64,
    /// default experiment's stop time [s] (the checks' stopTime)
    stop: f64,
}

unsafe impl Sync for Fixture {}
unsafe impl Send for Fixture {}

fn fixture(plant: Plant) -> &'static Fixture {
    static F: [OnceLock<Fixture>; 2] = [OnceLock::new(), OnceLock::new()];
    F[plant as usize].get_or_init(|| write_fixture(plant))
}

/// Write the unzipped FMU of `plant` below [`base_dir`].
fn write_fixture(plant: Plant) -> Fixture {
    let dir = base_dir().join(format!("{plant:?}"));
    let res = dir.join("resources with space");
    std::fs::create_dir_all(&res).unwrap();
    match plant {
        Plant::Ltv => {
            std::fs::write(res.join("scene.toml"), LTV_SCENE).unwrap();
            write_osc_npz(&res.join("osc.npz"));
        }
        Plant::Mechanism => std::fs::write(res.join("scene.toml"), one_link_scene()).unwrap(),
    }
    let model = load_model(&res);
    let scene = flexplant::scene::Scene::load(&res.join("scene.toml")).unwrap();
    let (guid, xml) = flexplant::fmi::guid_and_xml(&*model, &scene).unwrap();
    std::fs::write(dir.join("modelDescription.xml"), &xml).unwrap();
    let vars = parse_variables(&xml);
    let outputs = vars
        .iter()
        .filter(|v| v.causality == "output")
        .map(|v| (v.name.clone(), v.vr))
        .collect();
    let vr = vars.into_iter().map(|v| (v.name, v.vr)).collect();
    // percent-encoded file URI, as fmpy passes it
    let uri = format!("file://{}", res.to_str().unwrap().replace(' ', "%20"));
    let (input, output, input_scale) = match plant {
        Plant::Ltv => ("force", "x", 0.5),
        // sigma[2]: bending moment on the root element [N m]
        Plant::Mechanism => ("sigma[2]", "tip.v", 50.0),
    };
    Fixture {
        stop: model.description().default_experiment.stop_time,
        res,
        uri: CString::new(uri).unwrap(),
        guid: CString::new(guid).unwrap(),
        xml,
        vr,
        outputs,
        input,
        output,
        input_scale,
    }
}

/// The plant of the scene in `res`, built in this process (the library,
/// not the binary).
fn load_model(res: &std::path::Path) -> std::sync::Arc<dyn flexplant::plant::PlantModel> {
    let sc = flexplant::scene::Scene::load(&res.join("scene.toml")).unwrap();
    flexplant::scene::build_plant(&sc).unwrap()
}

/// One ScalarVariable of the XML.
#[derive(Debug, PartialEq)]
struct XmlVar {
    name: String,
    vr: Vr,
    causality: String,
    variability: String,
    unit: Option<String>,
}

fn parse_variables(xml: &str) -> Vec<XmlVar> {
    use quick_xml::events::Event;
    let mut r = quick_xml::Reader::from_str(xml);
    let mut out: Vec<XmlVar> = Vec::new();
    loop {
        match r.read_event().unwrap() {
            Event::Start(e) | Event::Empty(e) => {
                let attr = |k: &str| {
                    e.attributes()
                        .flatten()
                        .find(|a| a.key.as_ref() == k.as_bytes())
                        .map(|a| a.unescape_value().unwrap().into_owned())
                };
                match e.name().as_ref() {
                    b"ScalarVariable" => out.push(XmlVar {
                        name: attr("name").unwrap(),
                        vr: attr("valueReference").unwrap().parse().unwrap(),
                        causality: attr("causality").unwrap_or_else(|| "local".into()),
                        variability: attr("variability").unwrap_or_else(|| "continuous".into()),
                        unit: None,
                    }),
                    b"Real" | b"Integer" | b"Boolean" | b"Enumeration" => {
                        if let Some(v) = out.last_mut() {
                            v.unit = attr("unit");
                        }
                    }
                    _ => {}
                }
            }
            Event::Eof => break,
            _ => {}
        }
    }
    out
}

/// An instance with its own log.
struct Inst {
    c: Comp,
    lines: Box<Lines>,
    f: &'static Fixture,
}

unsafe impl Send for Inst {}

impl Inst {
    fn try_new(guid: &CStr, uri: &CStr, fmu_type: c_int) -> (Comp, Box<Lines>) {
        let lines: Box<Lines> = Box::default();
        let cb = Callbacks {
            logger: Some(unsafe {
                std::mem::transmute::<unsafe extern "C" fn(_, _, _, _, _, _), Logger>(capture)
            }),
            allocate: null(),
            free: null(),
            step_finished: null(),
            env: &*lines as *const Lines as *mut c_void,
        };
        let c = unsafe {
            (api().fmi2Instantiate)(
                c"hostile".as_ptr(),
                fmu_type,
                guid.as_ptr(),
                uri.as_ptr(),
                &cb,
                0,
                1,
            )
        };
        (c, lines)
    }
    /// An instance of `plant` in Instantiated.
    fn new(plant: Plant) -> Inst {
        let f = fixture(plant);
        let (c, lines) = Inst::try_new(&f.guid, &f.uri, CO_SIMULATION);
        assert!(
            !c.is_null(),
            "{plant:?}: instantiate failed: {:?}",
            lines.lock().unwrap()
        );
        Inst { c, lines, f }
    }
    /// An instance of `case` in StepComplete at t = 0 (stopTime = the
    /// default experiment's).
    fn started(case: Case) -> Inst {
        let i = Inst::new(case.plant);
        let a = api();
        unsafe {
            if let Some(fid) = case.fidelity {
                let vr = i.f.vr["fidelity"];
                assert_eq!((a.fmi2SetInteger)(i.c, &vr, 1, &fid), OK, "{}", i.last());
            }
            assert_eq!((a.fmi2SetupExperiment)(i.c, 0, 0.0, 0.0, 1, i.f.stop), OK);
            assert_eq!((a.fmi2EnterInitializationMode)(i.c), OK);
            assert_eq!((a.fmi2ExitInitializationMode)(i.c), OK, "{}", i.last());
        }
        i
    }
    /// The default case of `plant` (the mechanism at its default fidelity).
    fn started_plant(plant: Plant) -> Inst {
        Inst::started(Case {
            plant,
            fidelity: None,
        })
    }
    fn last(&self) -> String {
        let l = self.lines.lock().unwrap();
        l.iter()
            .rev()
            .find(|x| x.0 >= DISCARD)
            .map(|x| x.2.clone())
            .unwrap_or_else(|| format!("no error line in {l:?}"))
    }
    fn real(&self, name: &str) -> f64 {
        let vr = self.f.vr[name];
        let mut x = f64::NAN;
        assert_eq!(
            unsafe { (api().fmi2GetReal)(self.c, &vr, 1, &mut x) },
            OK,
            "{}",
            self.last()
        );
        x
    }
    fn set(&self, name: &str, x: f64) -> Status {
        let vr = self.f.vr[name];
        unsafe { (api().fmi2SetReal)(self.c, &vr, 1, &x) }
    }
    /// The fixture's output.
    fn out(&self) -> f64 {
        self.real(self.f.output)
    }
    /// Every output of the XML, in value-reference order (bits, so that
    /// comparisons are exact and NaN-safe).
    fn outputs(&self) -> Vec<u64> {
        let a = api();
        self.f
            .outputs
            .iter()
            .map(|(_, vr)| {
                let mut y = f64::NAN;
                assert_eq!(unsafe { (a.fmi2GetReal)(self.c, vr, 1, &mut y) }, OK);
                y.to_bits()
            })
            .collect()
    }
    /// Set the fixture's input.
    fn input(&self, u: f64) -> Status {
        self.set(self.f.input, u)
    }
    fn step(&self, t: f64, h: f64) -> Status {
        unsafe { (api().fmi2DoStep)(self.c, t, h, 1) }
    }
    /// Steps k0..k1 of 0.01 s, each must succeed.
    fn steps(&self, k0: usize, k1: usize) {
        for k in k0..k1 {
            assert_eq!(
                self.step(k as f64 * 0.01, 0.01),
                OK,
                "step {k}: {}",
                self.last()
            );
        }
    }
}

impl Drop for Inst {
    fn drop(&mut self) {
        unsafe { (api().fmi2FreeInstance)(self.c) }
    }
}

#[test]
fn all_34_functions_are_exported() {
    assert_eq!(Api::count(), 34);
    let a = api();
    unsafe {
        assert_eq!(CStr::from_ptr((a.fmi2GetVersion)()).to_bytes(), b"2.0");
        assert_eq!(
            CStr::from_ptr((a.fmi2GetTypesPlatform)()).to_bytes(),
            b"default"
        );
    }
}

#[test]
fn the_binary_steps_the_ltv_oscillator_to_the_analytic_solution() {
    let i = Inst::started(LTV);
    let mut t = 0.0;
    for _ in 0..100 {
        assert_eq!(i.step(t, 0.01), OK, "{}", i.last());
        t += 0.01;
    }
    // δq(0) = 1, ω = 2, no force: x = cos 2t; generalised-α (ρ∞ = 1, h = 1e-4)
    // phase error ~ ω³ h² t / 12 ≈ 7e-8
    let x = i.real("x");
    assert!(
        (x - 2.0f64.cos()).abs() < 1e-6,
        "x(1) = {x}, cos 2 = {}",
        2.0f64.cos()
    );
}

/// The binary driven through the C ABI only (fidelity by fmi2SetInteger,
/// input by fmi2SetReal, every output by fmi2GetReal) computes bit for bit
/// what the library computes when the same scene's plant is stepped directly
/// in this process, under a time-varying input.
fn the_binary_steps_bit_for_bit_like_the_plant_in_process(case: Case) {
    use flexplant::plant::NoLog;
    let f = fixture(case.plant);
    let model = load_model(&f.res);
    let desc = flexplant::fmi::describe(&*model);
    let mut values: Vec<f64> = desc
        .variables
        .iter()
        .map(|v| v.start.unwrap_or(0.0))
        .collect();
    if let Some(fid) = case.fidelity {
        values[f.vr["fidelity"] as usize] = fid as f64;
    }
    let mut plant = model.instantiate();
    plant.initialize(0.0, &mut values).unwrap();
    assert!(f.outputs.iter().any(|o| o.0 == f.output));
    let i = Inst::started(case);
    let vu = f.vr[f.input] as usize;
    let y0 = i.out();
    for k in 0..40 {
        let u = f.input_scale * (0.3 * k as f64).sin();
        values[vu] = u;
        assert_eq!(i.input(u), OK);
        let t = k as f64 * 0.01;
        plant.do_step(t, 0.01, &mut values, &mut NoLog).unwrap();
        assert_eq!(i.step(t, 0.01), OK, "{case:?} step {k}: {}", i.last());
        for (name, vr) in &f.outputs {
            let y = i.real(name);
            let want = values[*vr as usize];
            assert!(
                y.to_bits() == want.to_bits(),
                "{case:?} step {k}: {name} = {y} through the binary, {want} in process"
            );
        }
    }
    // the run moved the checked output (the comparison is not vacuous)
    assert_ne!(i.out(), y0, "{case:?}: {} did not move", f.output);
}

per_every_case!(the_binary_steps_bit_for_bit_like_the_plant_in_process);

fn every_function_called_in_a_wrong_state_is_an_error_with_a_log_line(plant: Plant) {
    let a = api();
    let f = fixture(plant);
    type Call = Box<dyn Fn(Comp) -> Status>;
    let mut x = 0.0;
    let px = &mut x as *mut f64 as usize;
    let vr = f.vr[f.output];
    // (name, call) pairs illegal in Instantiated
    let instantiated: Vec<(&str, Call)> = vec![
        (
            "fmi2DoStep",
            Box::new(move |c| unsafe { (a.fmi2DoStep)(c, 0.0, 0.1, 1) }),
        ),
        (
            "fmi2ExitInitializationMode",
            Box::new(move |c| unsafe { (a.fmi2ExitInitializationMode)(c) }),
        ),
        (
            "fmi2Terminate",
            Box::new(move |c| unsafe { (a.fmi2Terminate)(c) }),
        ),
        (
            "fmi2GetReal",
            Box::new(move |c| unsafe { (a.fmi2GetReal)(c, &vr, 1, px as *mut f64) }),
        ),
        (
            "fmi2CancelStep",
            Box::new(move |c| unsafe { (a.fmi2CancelStep)(c) }),
        ),
        (
            "fmi2GetRealStatus",
            Box::new(move |c| unsafe { (a.fmi2GetRealStatus)(c, 2, px as *mut f64) }),
        ),
        (
            "fmi2GetRealOutputDerivatives",
            Box::new(move |c| unsafe {
                (a.fmi2GetRealOutputDerivatives)(c, &vr, 1, &1, px as *mut f64)
            }),
        ),
    ];
    for (name, call) in &instantiated {
        let i = Inst::new(plant);
        assert_eq!(call(i.c), ERROR, "{name}");
        assert!(
            i.last().starts_with(&format!(
                "{name}: illegal call in state Instantiated (allowed: "
            )),
            "{name}: {}",
            i.last()
        );
        // the instance is now in Error; only reset brings it back
        assert_eq!(
            unsafe { (a.fmi2SetupExperiment)(i.c, 0, 0.0, 0.0, 0, 0.0) },
            ERROR
        );
        assert!(i.last().contains("illegal call in state Error"));
        assert_eq!(unsafe { (a.fmi2Reset)(i.c) }, OK);
        assert_eq!(
            unsafe { (a.fmi2SetupExperiment)(i.c, 0, 0.0, 0.0, 0, 0.0) },
            OK
        );
    }
    let step_complete: Vec<(&str, Call)> = vec![
        (
            "fmi2SetupExperiment",
            Box::new(move |c| unsafe { (a.fmi2SetupExperiment)(c, 0, 0.0, 0.0, 0, 0.0) }),
        ),
        (
            "fmi2EnterInitializationMode",
            Box::new(move |c| unsafe { (a.fmi2EnterInitializationMode)(c) }),
        ),
        (
            "fmi2ExitInitializationMode",
            Box::new(move |c| unsafe { (a.fmi2ExitInitializationMode)(c) }),
        ),
        (
            "fmi2CancelStep",
            Box::new(move |c| unsafe { (a.fmi2CancelStep)(c) }),
        ),
    ];
    for (name, call) in &step_complete {
        let i = Inst::started_plant(plant);
        assert_eq!(call(i.c), ERROR, "{name}");
        assert!(
            i.last().contains("illegal call in state StepComplete"),
            "{name}: {}",
            i.last()
        );
    }
    let i = Inst::started_plant(plant);
    unsafe {
        assert_eq!((a.fmi2Terminate)(i.c), OK);
        assert_eq!(i.step(0.0, 0.1), ERROR);
        assert!(i
            .last()
            .contains("fmi2DoStep: illegal call in state Terminated"));
    }
    let i = Inst::started_plant(plant);
    assert_eq!(i.set(f.output, 1.0), ERROR, "an output may not be set");
    assert!(
        i.last().contains(&format!(
            "{} (Output, Continuous) may not be set in state StepComplete",
            f.output
        )),
        "{}",
        i.last()
    );
    let i = Inst::started_plant(plant);
    assert_eq!(
        i.set("rhoInf", 0.5),
        ERROR,
        "a fixed parameter after initialization"
    );
}

per_plant!(every_function_called_in_a_wrong_state_is_an_error_with_a_log_line);

fn unknown_value_references_null_arrays_nan_and_bad_steps_are_errors(plant: Plant) {
    let a = api();
    let f = fixture(plant);
    let n = f.vr.len();
    let i = Inst::started_plant(plant);
    let mut x = 0.0;
    assert!(n < 999);
    assert_eq!(unsafe { (a.fmi2GetReal)(i.c, &999, 1, &mut x) }, ERROR);
    assert_eq!(
        i.last(),
        format!(
            "fmi2GetReal: unknown value reference 999 (valid: 0..{})",
            n - 1
        )
    );
    let i = Inst::started_plant(plant);
    assert_eq!(unsafe { (a.fmi2GetReal)(i.c, null(), 3, &mut x) }, ERROR);
    assert!(i
        .last()
        .contains("expected a non-NULL vr array of length 3 but was NULL"));
    let i = Inst::started_plant(plant);
    let vr = f.vr[f.input];
    assert_eq!(unsafe { (a.fmi2SetReal)(i.c, &vr, 1, null()) }, ERROR);
    assert!(i.last().contains("expected a non-NULL value array"));
    let i = Inst::started_plant(plant);
    assert_eq!(
        unsafe { (a.fmi2GetReal)(i.c, null(), 0, null_mut()) },
        OK,
        "n = 0 with NULL is fine"
    );
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let i = Inst::started_plant(plant);
        assert_eq!(i.input(bad), ERROR);
        assert_eq!(
            i.last(),
            format!("fmi2SetReal: {} must be finite but was {bad}", f.input)
        );
    }
    for h in [0.0, -1e-3, f64::NAN] {
        let i = Inst::started_plant(plant);
        assert_eq!(i.step(0.0, h), ERROR);
        assert!(i
            .last()
            .contains(&format!("expected communicationStepSize > 0 but was {h}")));
    }
    let i = Inst::started_plant(plant);
    assert_eq!(i.step(0.0, 0.25), OK);
    assert_eq!(i.step(0.2, 0.05), ERROR);
    assert_eq!(
        i.last(),
        "fmi2DoStep: expected currentCommunicationPoint = 0.25 but was 0.2"
    );
    let i = Inst::started_plant(plant);
    assert_eq!(i.step(0.0, f.stop + 0.5), ERROR);
    assert!(
        i.last().contains(&format!("stopTime = {}", f.stop)),
        "{}",
        i.last()
    );
    let i = Inst::started_plant(plant);
    let mut b = 0;
    assert_eq!(
        unsafe { (a.fmi2GetInteger)(i.c, &f.vr[f.output], 1, &mut b) },
        ERROR
    );
    assert!(i.last().contains("is Real, not Integer"));
    let i = Inst::started_plant(plant);
    let cat = c"logNothing".as_ptr();
    assert_eq!(unsafe { (a.fmi2SetDebugLogging)(i.c, 1, 1, &cat) }, ERROR);
    assert!(i.last().contains("unknown log category \"logNothing\""));
    // calls on a NULL instance
    unsafe {
        assert_eq!((a.fmi2DoStep)(null_mut(), 0.0, 0.1, 1), ERROR);
        assert_eq!((a.fmi2GetReal)(null_mut(), null(), 0, null_mut()), ERROR);
        (a.fmi2FreeInstance)(null_mut());
    }
}

per_plant!(unknown_value_references_null_arrays_nan_and_bad_steps_are_errors);

fn wrong_guid_bad_uri_missing_scene_and_model_exchange_are_refused_with_a_reason(plant: Plant) {
    let f = fixture(plant);
    let (c, lines) = Inst::try_new(
        c"{00000000-0000-0000-0000-000000000000}",
        &f.uri,
        CO_SIMULATION,
    );
    assert!(c.is_null());
    let msg = &lines.lock().unwrap()[0].2;
    assert_eq!(
        msg,
        &format!(
            "fmi2Instantiate: expected GUID {} but was {{00000000-0000-0000-0000-000000000000}}",
            f.guid.to_str().unwrap()
        )
    );
    let (c, lines) = Inst::try_new(&f.guid, c"http://example.com/resources", CO_SIMULATION);
    assert!(c.is_null());
    assert!(lines.lock().unwrap()[0].2.contains("expected a file URI"));
    let (c, lines) = Inst::try_new(&f.guid, c"file:///nonexistent/resources", CO_SIMULATION);
    assert!(c.is_null());
    assert!(
        lines.lock().unwrap()[0]
            .2
            .contains("/nonexistent/resources/scene.toml"),
        "{:?}",
        lines
    );
    let (c, lines) = Inst::try_new(&f.guid, &f.uri, 0);
    assert!(c.is_null());
    assert!(lines.lock().unwrap()[0]
        .2
        .contains("expected fmuType = fmi2CoSimulation (1) but was 0"));
    // trailing slash and file:/ forms are accepted
    for uri in [
        format!("{}/", f.uri.to_str().unwrap()),
        f.uri.to_str().unwrap().replacen("file://", "file:", 1),
    ] {
        let (c, _lines) = Inst::try_new(&f.guid, &CString::new(uri).unwrap(), CO_SIMULATION);
        assert!(!c.is_null());
        unsafe { (api().fmi2FreeInstance)(c) };
    }
    // NULL callbacks: no logger to tell, but no crash and NULL
    let c = unsafe {
        (api().fmi2Instantiate)(
            c"x".as_ptr(),
            1,
            f.guid.as_ptr(),
            f.uri.as_ptr(),
            null(),
            0,
            0,
        )
    };
    assert!(c.is_null());
}

per_plant!(wrong_guid_bad_uri_missing_scene_and_model_exchange_are_refused_with_a_reason);

fn fmu_states_survive_serialisation_and_abuse_is_detected(case: Case) {
    let a = api();
    let i = Inst::started(case);
    unsafe {
        assert_eq!(i.input(i.f.input_scale), OK);
        i.steps(0, 10);
        let mut s: *mut c_void = null_mut();
        assert_eq!((a.fmi2GetFMUstate)(i.c, &mut s), OK);
        let mut size = 0usize;
        assert_eq!((a.fmi2SerializedFMUstateSize)(i.c, s, &mut size), OK);
        let mut bytes = vec![0 as c_char; size];
        assert_eq!(
            (a.fmi2SerializeFMUstate)(i.c, s, bytes.as_mut_ptr(), size),
            OK
        );
        assert_eq!(
            &bytes[..8].iter().map(|&b| b as u8).collect::<Vec<_>>(),
            b"FLXPSTAT"
        );
        i.steps(10, 30);
        let x_ref = i.outputs();
        // restore in a fresh instance from the bytes
        let j = Inst::started(case);
        let mut s2: *mut c_void = null_mut();
        assert_eq!(
            (a.fmi2DeSerializeFMUstate)(j.c, bytes.as_ptr(), size, &mut s2),
            OK
        );
        assert_eq!((a.fmi2SetFMUstate)(j.c, s2), OK);
        j.steps(10, 30);
        assert_eq!(
            j.outputs(),
            x_ref,
            "{case:?}: outputs after the restored state"
        );
        // double free
        let stale = s;
        assert_eq!((a.fmi2FreeFMUstate)(i.c, &mut s), OK);
        assert!(s.is_null());
        assert_eq!((a.fmi2FreeFMUstate)(i.c, &mut s), OK);
        let mut st = stale;
        assert_eq!((a.fmi2FreeFMUstate)(i.c, &mut st), ERROR);
        assert!(i
            .last()
            .contains("is not one (freed, foreign or never created)"));
        // a state of instance j is foreign to instance k
        let k = Inst::started(case);
        assert_eq!((a.fmi2SetFMUstate)(k.c, s2), ERROR);
        // garbage, truncated, corrupted
        let k = Inst::started(case);
        let garbage = [0x5a as c_char; 200];
        let mut s3: *mut c_void = null_mut();
        assert_eq!(
            (a.fmi2DeSerializeFMUstate)(k.c, garbage.as_ptr(), garbage.len(), &mut s3),
            ERROR
        );
        assert!(
            k.last()
                .contains("expected a flexplant FMU state (magic \"FLXPSTAT\")"),
            "{}",
            k.last()
        );
        for cut in [0, 7, 20, size / 2, size - 1] {
            let k = Inst::started(case);
            assert_eq!(
                (a.fmi2DeSerializeFMUstate)(k.c, bytes.as_ptr(), cut, &mut s3),
                ERROR,
                "cut {cut}"
            );
            assert!(k.last().starts_with("fmi2DeSerializeFMUstate: "));
        }
        let k = Inst::started(case);
        let mut bad = bytes.clone();
        bad[size - 20] ^= 1;
        assert_eq!(
            (a.fmi2DeSerializeFMUstate)(k.c, bad.as_ptr(), size, &mut s3),
            ERROR
        );
        assert!(k.last().contains("checksum mismatch"));
        let k = Inst::started(case);
        assert_eq!((a.fmi2DeSerializeFMUstate)(k.c, null(), 10, &mut s3), ERROR);
    }
}

per_every_case!(fmu_states_survive_serialisation_and_abuse_is_detected);

/// Run `steps` steps of 0.01 s with input `u`, return the trace of every
/// output (bits).
fn trace(case: Case, u: f64, steps: usize) -> Vec<Vec<u64>> {
    let i = Inst::started(case);
    assert_eq!(i.input(u), OK);
    (0..steps)
        .map(|k| {
            assert_eq!(i.step(k as f64 * 0.01, 0.01), OK, "{}", i.last());
            i.outputs()
        })
        .collect()
}

fn eight_instances_in_parallel_threads_equal_single_thread_runs(case: Case) {
    let scale = fixture(case.plant).input_scale;
    let inputs: Vec<f64> = (0..8).map(|k| 0.5 * scale * k as f64).collect();
    let serial: Vec<_> = inputs.iter().map(|&u| trace(case, u, 50)).collect();
    let parallel: Vec<_> = std::thread::scope(|s| {
        let hs: Vec<_> = inputs
            .iter()
            .map(|&u| s.spawn(move || trace(case, u, 50)))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(serial == parallel, "{case:?}: parallel runs differ");
    // the state evolved over the run (the comparison is not vacuous)
    assert_ne!(serial[7][0], serial[7][49], "{case:?}");
}

per_every_case!(eight_instances_in_parallel_threads_equal_single_thread_runs);

/// The fixture's input reaches the plant: two runs that differ only in the
/// input give different output traces.
fn a_different_input_gives_different_outputs(case: Case) {
    let scale = fixture(case.plant).input_scale;
    assert_ne!(
        trace(case, 0.0, 30),
        trace(case, scale, 30),
        "{case:?}: {} = {scale} changed no output in 30 steps",
        fixture(case.plant).input
    );
}

per_every_case!(a_different_input_gives_different_outputs);

fn a_thousand_instantiate_free_cycles_do_not_fail(plant: Plant) {
    for k in 0..1000 {
        let i = Inst::new(plant);
        if k % 100 == 0 {
            unsafe { assert_eq!((api().fmi2SetupExperiment)(i.c, 0, 0.0, 0.0, 0, 0.0), OK) };
        }
    }
}

per_plant!(a_thousand_instantiate_free_cycles_do_not_fail);

fn xml_variables_equal_the_table_and_the_binary_accepts_exactly_its_guid(plant: Plant) {
    let f = fixture(plant);
    let model = load_model(&f.res);
    let table = flexplant::fmi::describe(&*model);
    let xml_vars = parse_variables(&f.xml);
    assert_eq!(xml_vars.len(), table.variables.len());
    for (vr, (x, t)) in xml_vars.iter().zip(&table.variables).enumerate() {
        assert_eq!(x.vr as usize, vr);
        assert_eq!(x.name, t.name);
        assert_eq!(
            x.causality.to_lowercase(),
            format!("{:?}", t.causality).to_lowercase()
        );
        assert_eq!(
            x.variability.to_lowercase(),
            format!("{:?}", t.variability).to_lowercase()
        );
        assert_eq!(x.unit, t.unit);
    }
    let guid_attr = format!("guid=\"{}\"", f.guid.to_str().unwrap());
    assert!(f.xml.contains(&guid_attr));
    // the binary accepts the XML's GUID (fixture instances) and nothing else
    let mut other = f.guid.to_str().unwrap().to_string();
    let last = other.pop().unwrap();
    let flipped = other
        .pop()
        .map(|c| if c == '0' { '1' } else { '0' })
        .unwrap();
    other.push(flipped);
    other.push(last);
    let (c, _lines) = Inst::try_new(&CString::new(other).unwrap(), &f.uri, CO_SIMULATION);
    assert!(c.is_null());
    drop(Inst::new(plant));
}

per_plant!(xml_variables_equal_the_table_and_the_binary_accepts_exactly_its_guid);

/// Steps 0..30 with the input at its scale, serialises the state, then
/// steps 30..60. Returns (state bytes, every output at step 60, bits).
fn serialised_midway(case: Case) -> (Vec<c_char>, Vec<u64>) {
    let a = api();
    let i = Inst::started(case);
    assert_eq!(i.input(i.f.input_scale), OK);
    i.steps(0, 30);
    unsafe {
        let mut s: *mut c_void = null_mut();
        assert_eq!((a.fmi2GetFMUstate)(i.c, &mut s), OK);
        let mut size = 0usize;
        assert_eq!((a.fmi2SerializedFMUstateSize)(i.c, s, &mut size), OK);
        let mut bytes = vec![0 as c_char; size];
        assert_eq!(
            (a.fmi2SerializeFMUstate)(i.c, s, bytes.as_mut_ptr(), size),
            OK
        );
        assert_eq!((a.fmi2FreeFMUstate)(i.c, &mut s), OK);
        i.steps(30, 60);
        (bytes, i.outputs())
    }
}

#[test]
#[ignore = "helper process of a_state_serialised_in_one_process_restores_in_another"]
fn helper_write_serialised_state() {
    let out = PathBuf::from(std::env::var_os("FLEXPLANT_STATE_OUT").expect("helper only"));
    let name = std::env::var("FLEXPLANT_CASE").expect("helper only");
    let case = CASES.iter().find(|c| c.0 == name).expect("a case name").1;
    let (bytes, y) = serialised_midway(case);
    std::fs::write(&out, bytes.iter().map(|&b| b as u8).collect::<Vec<u8>>()).unwrap();
    let y: Vec<String> = y.iter().map(u64::to_string).collect();
    std::fs::write(out.with_extension("y"), y.join(" ")).unwrap();
}

fn a_state_serialised_in_one_process_restores_in_another(case: Case) {
    let name = CASES.iter().find(|c| c.1 == case).unwrap().0;
    let out = base_dir().join(format!("state-from-child-{name}.bin"));
    let status = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "helper_write_serialised_state",
            "--test-threads=1",
        ])
        .env("FLEXPLANT_STATE_OUT", &out)
        .env("FLEXPLANT_CASE", name)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(
        status.success(),
        "{case:?}: helper process failed: {status}"
    );
    let bytes: Vec<c_char> = std::fs::read(&out)
        .unwrap()
        .into_iter()
        .map(|b| b as c_char)
        .collect();
    let y_child: Vec<u64> = std::fs::read_to_string(out.with_extension("y"))
        .unwrap()
        .split(' ')
        .map(|w| w.parse().unwrap())
        .collect();
    let a = api();
    let i = Inst::started(case);
    unsafe {
        let mut s: *mut c_void = null_mut();
        assert_eq!(
            (a.fmi2DeSerializeFMUstate)(i.c, bytes.as_ptr(), bytes.len(), &mut s),
            OK,
            "{}",
            i.last()
        );
        assert_eq!((a.fmi2SetFMUstate)(i.c, s), OK);
    }
    i.steps(30, 60);
    assert_eq!(
        i.outputs(),
        y_child,
        "{case:?}: restored run vs the child's"
    );
    // and the same run in this process agrees (the state carried everything)
    assert_eq!(serialised_midway(case).1, y_child, "{case:?}");
}

per_every_case!(a_state_serialised_in_one_process_restores_in_another);

/// The FMI 2.0 CS table of allowed calls (standard §4.2.4, transcribed here
/// independently of the FMU's own table) for the states an importer can
/// reach with this plant: (function, allowed in Instantiated,
/// InitializationMode, StepComplete, Terminated, Error). Leniency: Set* in
/// Instantiated is allowed by the standard for exact/approx variables and by
/// this FMU also for inputs (the test sets an input).
const STANDARD: [(&str, [bool; 5]); 30] = [
    ("fmi2SetDebugLogging", [true, true, true, true, true]),
    ("fmi2SetupExperiment", [true, false, false, false, false]),
    (
        "fmi2EnterInitializationMode",
        [true, false, false, false, false],
    ),
    (
        "fmi2ExitInitializationMode",
        [false, true, false, false, false],
    ),
    ("fmi2Terminate", [false, false, true, false, false]),
    ("fmi2Reset", [true, true, true, true, true]),
    ("fmi2GetReal", [false, true, true, true, true]),
    ("fmi2GetInteger", [false, true, true, true, true]),
    ("fmi2GetBoolean", [false, true, true, true, true]),
    ("fmi2GetString", [false, true, true, true, true]),
    ("fmi2SetReal", [true, true, true, false, false]),
    ("fmi2SetInteger", [true, true, true, false, false]),
    ("fmi2SetBoolean", [true, true, true, false, false]),
    ("fmi2SetString", [true, true, true, false, false]),
    ("fmi2GetFMUstate", [true, true, true, true, true]),
    ("fmi2FreeFMUstate", [true, true, true, true, true]),
    ("fmi2SerializedFMUstateSize", [true, true, true, true, true]),
    ("fmi2SerializeFMUstate", [true, true, true, true, true]),
    ("fmi2DeSerializeFMUstate", [true, true, true, true, true]),
    (
        "fmi2GetDirectionalDerivative",
        [false, true, true, true, true],
    ),
    (
        "fmi2SetRealInputDerivatives",
        [true, true, true, false, false],
    ),
    (
        "fmi2GetRealOutputDerivatives",
        [false, false, true, true, true],
    ),
    ("fmi2DoStep", [false, false, true, false, false]),
    ("fmi2CancelStep", [false, false, false, false, false]),
    ("fmi2GetStatus", [false, false, true, true, false]),
    ("fmi2GetRealStatus", [false, false, true, true, false]),
    ("fmi2GetIntegerStatus", [false, false, true, true, false]),
    ("fmi2GetBooleanStatus", [false, false, true, true, false]),
    ("fmi2GetStringStatus", [false, false, true, true, false]),
    ("fmi2SetFMUstate", [true, true, true, true, true]),
];

const STATES: [&str; 5] = [
    "Instantiated",
    "InitializationMode",
    "StepComplete",
    "Terminated",
    "Error",
];

fn in_state(plant: Plant, k: usize) -> Inst {
    let a = api();
    let i = Inst::new(plant);
    unsafe {
        match STATES[k] {
            "Instantiated" => {}
            "InitializationMode" => {
                assert_eq!((a.fmi2SetupExperiment)(i.c, 0, 0.0, 0.0, 0, 0.0), OK);
                assert_eq!((a.fmi2EnterInitializationMode)(i.c), OK);
            }
            "StepComplete" | "Terminated" => {
                assert_eq!((a.fmi2SetupExperiment)(i.c, 0, 0.0, 0.0, 0, 0.0), OK);
                assert_eq!((a.fmi2EnterInitializationMode)(i.c), OK);
                assert_eq!((a.fmi2ExitInitializationMode)(i.c), OK);
                if STATES[k] == "Terminated" {
                    assert_eq!((a.fmi2Terminate)(i.c), OK);
                }
            }
            _ => assert_eq!((a.fmi2CancelStep)(i.c), ERROR),
        }
    }
    i.lines.lock().unwrap().clear();
    i
}

/// Call `name` with well-formed arguments.
unsafe fn call(name: &str, i: &Inst) -> Status {
    let a = api();
    let c = i.c;
    let x = i.f.vr[i.f.output];
    let force = i.f.vr[i.f.input];
    let mut r = 0.0;
    let mut n: c_int = 0;
    let mut s: *const c_char = null();
    let mut st: *mut c_void = null_mut();
    let mut size = 0usize;
    let mut buf = [0 as c_char; 8];
    match name {
        "fmi2SetDebugLogging" => (a.fmi2SetDebugLogging)(c, 1, 0, null()),
        "fmi2SetupExperiment" => (a.fmi2SetupExperiment)(c, 0, 0.0, 0.0, 0, 0.0),
        "fmi2EnterInitializationMode" => (a.fmi2EnterInitializationMode)(c),
        "fmi2ExitInitializationMode" => (a.fmi2ExitInitializationMode)(c),
        "fmi2Terminate" => (a.fmi2Terminate)(c),
        "fmi2Reset" => (a.fmi2Reset)(c),
        "fmi2GetReal" => (a.fmi2GetReal)(c, &x, 1, &mut r),
        "fmi2GetInteger" => (a.fmi2GetInteger)(c, null(), 0, &mut n),
        "fmi2GetBoolean" => (a.fmi2GetBoolean)(c, null(), 0, &mut n),
        "fmi2GetString" => (a.fmi2GetString)(c, null(), 0, &mut s),
        "fmi2SetReal" => (a.fmi2SetReal)(c, &force, 1, &0.0),
        "fmi2SetInteger" => (a.fmi2SetInteger)(c, null(), 0, null()),
        "fmi2SetBoolean" => (a.fmi2SetBoolean)(c, null(), 0, null()),
        "fmi2SetString" => (a.fmi2SetString)(c, null(), 0, null()),
        "fmi2GetFMUstate" => (a.fmi2GetFMUstate)(c, &mut st),
        "fmi2FreeFMUstate" => (a.fmi2FreeFMUstate)(c, &mut st),
        // on a state pointer the instance never handed out: a different error
        "fmi2SerializedFMUstateSize" => (a.fmi2SerializedFMUstateSize)(c, st, &mut size),
        "fmi2SerializeFMUstate" => (a.fmi2SerializeFMUstate)(c, st, buf.as_mut_ptr(), 8),
        "fmi2DeSerializeFMUstate" => (a.fmi2DeSerializeFMUstate)(c, buf.as_ptr(), 8, &mut st),
        "fmi2SetFMUstate" => (a.fmi2SetFMUstate)(c, st),
        "fmi2GetDirectionalDerivative" => {
            (a.fmi2GetDirectionalDerivative)(c, null(), 0, null(), 0, null(), null_mut())
        }
        "fmi2SetRealInputDerivatives" => {
            (a.fmi2SetRealInputDerivatives)(c, null(), 0, null(), null())
        }
        "fmi2GetRealOutputDerivatives" => {
            (a.fmi2GetRealOutputDerivatives)(c, null(), 0, null(), null_mut())
        }
        "fmi2DoStep" => (a.fmi2DoStep)(c, 0.0, 0.01, 1),
        "fmi2CancelStep" => (a.fmi2CancelStep)(c),
        "fmi2GetStatus" => (a.fmi2GetStatus)(c, 0, &mut n),
        "fmi2GetRealStatus" => (a.fmi2GetRealStatus)(c, 2, &mut r),
        "fmi2GetIntegerStatus" => (a.fmi2GetIntegerStatus)(c, 0, &mut n),
        "fmi2GetBooleanStatus" => (a.fmi2GetBooleanStatus)(c, 3, &mut n),
        "fmi2GetStringStatus" => (a.fmi2GetStringStatus)(c, 0, &mut s),
        _ => unreachable!("{name}"),
    }
}

fn every_function_in_every_reachable_state_follows_the_standard_table(plant: Plant) {
    let mut checked = 0;
    for (name, allowed) in STANDARD {
        for (k, state) in STATES.iter().enumerate() {
            let i = in_state(plant, k);
            let status = unsafe { call(name, &i) };
            let illegal = format!("{name}: illegal call in state {state} (allowed: ");
            let lines = i.lines.lock().unwrap().clone();
            let logged_illegal = lines.iter().any(|l| l.2.starts_with(&illegal));
            if allowed[k] {
                assert!(
                    !logged_illegal,
                    "{name} in {state} must be allowed: {lines:?}"
                );
            } else {
                assert_eq!(status, ERROR, "{name} in {state}");
                assert!(
                    logged_illegal,
                    "{name} in {state}: expected {illegal:?} in {lines:?}"
                );
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 150);
}

per_plant!(every_function_in_every_reachable_state_follows_the_standard_table);
