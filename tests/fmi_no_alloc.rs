//! The hot path allocates nothing: fmi2SetReal, fmi2DoStep and fmi2GetReal
//! on an LTV instance and on the mechanism FMU in every fidelity (inputs
//! that jump at every communication point, exact and tabulated Mee/u0;
//! logging off) are counted by a test allocator.
//!
//! The counter is per thread (a `const` thread-local `Cell`, no destructor),
//! so other tests of this binary cannot disturb it.

use flexplant::fmi::abi::{Fmi2CallbackFunctions, Fmi2Component, FMI2_OK};
use flexplant::fmi::exports::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::ffi::CString;
use std::ptr::null_mut;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static A: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

/// A directory removed when dropped (also when the test fails).
struct TempDir(std::path::PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A co-simulation instance of the FMU whose resources are in `res`
/// (logging off).
unsafe fn instantiate(res: &std::path::Path, guid: &CString) -> Fmi2Component {
    let uri = CString::new(format!("file://{}", res.display())).unwrap();
    let cb = Fmi2CallbackFunctions {
        logger: None,
        allocate_memory: None,
        free_memory: None,
        step_finished: None,
        component_environment: null_mut(),
    };
    let c = fmi2Instantiate(
        c"noalloc".as_ptr(),
        1,
        guid.as_ptr(),
        uri.as_ptr(),
        &cb,
        0,
        0,
    );
    assert!(!c.is_null());
    c
}

#[test]
fn set_step_get_allocate_nothing() {
    let dir =
        TempDir(std::env::temp_dir().join(format!("flexplant-noalloc-{}", std::process::id())));
    let res = &dir.0;
    std::fs::create_dir_all(res).unwrap();
    std::fs::write(
        res.join("scene.toml"),
        "[plant]\nkind = \"ltv\"\ndata = \"d.npz\"\n[integrator]\nmax_step = 1e-3\n",
    )
    .unwrap();
    use flexplant::npz::{write_npz, NpyArray};
    let a = |shape: Vec<usize>, d: Vec<f64>| NpyArray::new(shape, d);
    // 2 DOFs, tabulated stiffness (interpolation on the hot path)
    write_npz(
        &res.join("d.npz"),
        &[
            ("t", &a(vec![3], vec![0.0, 1.0, 2.0])),
            ("M", &a(vec![2, 2], vec![1.0, 0.0, 0.0, 2.0])),
            ("C", &a(vec![2, 2], vec![0.1, 0.0, 0.0, 0.1])),
            (
                "K",
                &a(
                    vec![3, 2, 2],
                    vec![
                        10.0, -1.0, -1.0, 5.0, 12.0, -1.0, -1.0, 6.0, 9.0, -2.0, -2.0, 5.0,
                    ],
                ),
            ),
            ("B", &a(vec![2, 1], vec![1.0, 0.0])),
            ("Cy", &a(vec![1, 2], vec![1.0, 1.0])),
        ],
    )
    .unwrap();
    let scene = flexplant::scene::Scene::load(&res.join("scene.toml")).unwrap();
    let model = flexplant::scene::build_plant(&scene).unwrap();
    let desc = flexplant::fmi::describe(&*model);
    let guid = CString::new(flexplant::fmi::guid_and_xml(&*model, &scene).unwrap().0).unwrap();
    let vr_u = desc
        .variables
        .iter()
        .position(|v| v.name == "u[1]")
        .unwrap() as u32;
    let vr_y = desc
        .variables
        .iter()
        .position(|v| v.name == "y[1]")
        .unwrap() as u32;
    unsafe {
        let c = instantiate(res, &guid);
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), FMI2_OK);
        assert_eq!(fmi2EnterInitializationMode(c), FMI2_OK);
        assert_eq!(fmi2ExitInitializationMode(c), FMI2_OK);
        // one warm-up step (lazy first-step work, if any, is not the hot path)
        assert_eq!(fmi2DoStep(c, 0.0, 0.01, 1), FMI2_OK);
        let before = allocations();
        let mut y = 0.0;
        for k in 1..150 {
            let u = (k as f64 * 0.1).sin();
            assert_eq!(fmi2SetReal(c, &vr_u, 1, &u), FMI2_OK);
            assert_eq!(fmi2DoStep(c, k as f64 * 0.01, 0.01, 1), FMI2_OK);
            assert_eq!(fmi2GetReal(c, &vr_y, 1, &mut y), FMI2_OK);
        }
        let during = allocations() - before;
        assert!(y.is_finite() && y != 0.0, "the loop did something: y = {y}");
        fmi2FreeInstance(c);
        assert_eq!(during, 0, "allocations in 149 set/step/get cycles");
    }
}

/// A parameter: name, kind ('i' Integer/Enumeration, 'b' Boolean, else
/// Real), value.
type Param<'a> = (&'a str, char, f64);

/// Allocations in 100 set/step/get cycles (inputs jumping at every
/// communication point) of the two-link mechanism FMU with the given
/// (value reference name, kind, value) parameters, after one warm-up step;
/// `extra` is appended to the scene.
fn mechanism_allocations(params: &[Param], extra: &str) -> usize {
    let dir = TempDir(std::env::temp_dir().join(format!(
        "flexplant-noalloc-mech-{}-{}-{}",
        std::process::id(),
        extra.len(),
        params
            .iter()
            .map(|(n, _, v)| format!("{}{v}", n.len()))
            .collect::<String>()
    )));
    let res = &dir.0;
    std::fs::create_dir_all(res).unwrap();
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/two_link_planar/scene.toml");
    let text = std::fs::read_to_string(scene)
        .unwrap()
        .replace("t_end = 1.5 ", "t_end = 0.2 ")
        + extra;
    std::fs::write(res.join("scene.toml"), text).unwrap();
    let scene = flexplant::scene::Scene::load(&res.join("scene.toml")).unwrap();
    let model = flexplant::scene::build_plant(&scene).unwrap();
    let desc = flexplant::fmi::describe(&*model);
    let guid = CString::new(flexplant::fmi::guid_and_xml(&*model, &scene).unwrap().0).unwrap();
    let vr = |name: &str| desc.value_reference(name).unwrap() as u32;
    let (du, de, mee, u0) = (
        [vr("du[1]"), vr("du[2]")],
        [vr("de[1]"), vr("de[2]")],
        vr("Mee[1,1]"),
        vr("u0[2]"),
    );
    let h = 1e-3;
    unsafe {
        let c = instantiate(res, &guid);
        for &(name, kind, v) in params {
            let r = vr(name);
            let st = match kind {
                'i' => fmi2SetInteger(c, &r, 1, &(v as i32)),
                'b' => fmi2SetBoolean(c, &r, 1, &(v as i32)),
                _ => fmi2SetReal(c, &r, 1, &v),
            };
            assert_eq!(st, FMI2_OK, "set {name}");
        }
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), FMI2_OK);
        assert_eq!(fmi2EnterInitializationMode(c), FMI2_OK);
        assert_eq!(fmi2ExitInitializationMode(c), FMI2_OK);
        assert_eq!(fmi2DoStep(c, 0.0, h, 1), FMI2_OK);
        let before = allocations();
        let (mut e, mut m, mut u) = ([0.0; 2], 0.0, 0.0);
        for k in 1..101 {
            let d = [
                0.3 * (k as f64 * 0.37).sin(),
                -0.2 * (k as f64 * 0.53).cos(),
            ];
            assert_eq!(fmi2SetReal(c, du.as_ptr(), 2, d.as_ptr()), FMI2_OK);
            assert_eq!(fmi2DoStep(c, k as f64 * h, h, 1), FMI2_OK, "step {k}");
            assert_eq!(fmi2GetReal(c, de.as_ptr(), 2, e.as_mut_ptr()), FMI2_OK);
            assert_eq!(fmi2GetReal(c, &mee, 1, &mut m), FMI2_OK);
            assert_eq!(fmi2GetReal(c, &u0, 1, &mut u), FMI2_OK);
        }
        let during = allocations() - before;
        assert!(
            e[0] != 0.0 && e[0].is_finite() && m > 0.0 && u.is_finite(),
            "the loop did something: de = {e:?}, Mee[1,1] = {m}, u0[2] = {u}"
        );
        fmi2FreeInstance(c);
        during
    }
}

#[test]
fn mechanism_fmu_steps_allocate_nothing_in_every_fidelity() {
    let cases: [(&str, &[Param]); 7] = [
        ("nonlinear", &[("fidelity", 'i', 1.0)]),
        ("perturbation", &[("fidelity", 'i', 2.0)]),
        (
            "perturbation, tabulated Mee/u0",
            &[("fidelity", 'i', 2.0), ("exactNominalOutputs", 'b', 0.0)],
        ),
        (
            "ami mdm, 2 modes",
            &[
                ("fidelity", 'i', 3.0),
                ("modes", 'i', 2.0),
                ("modeCorrection", 'i', 1.0),
            ],
        ),
        (
            "ami mam, 4 modes",
            &[
                ("fidelity", 'i', 3.0),
                ("modes", 'i', 4.0),
                ("modeCorrection", 'i', 2.0),
            ],
        ),
        (
            "ami excitation, 4 modes",
            &[
                ("fidelity", 'i', 3.0),
                ("modes", 'i', 4.0),
                ("modeCorrection", 'i', 3.0),
            ],
        ),
        (
            "ami mam, tabulated Mee/u0",
            &[("fidelity", 'i', 3.0), ("exactNominalOutputs", 'b', 0.0)],
        ),
    ];
    let counts: Vec<(&str, usize)> = cases
        .iter()
        .map(|(name, p)| (*name, mechanism_allocations(p, "")))
        .collect();
    assert!(
        counts.iter().all(|(_, n)| *n == 0),
        "allocations in 100 set/step/get cycles: {counts:?}"
    );
}

#[test]
fn perturbation_steps_allocate_nothing_with_more_than_64_output_rows() {
    // 20 more output points: 2 joints + 3 × (22 points + the joint node) =
    // 71 position/joint rows, beyond a 64-row stack buffer
    let extra: String = (0..20)
        .map(|k| format!("\n[[outputs]]\nname = \"p{k}\"\nnode = \"tip\"\n"))
        .collect();
    let cases: [(&str, &[Param]); 2] = [
        ("perturbation", &[("fidelity", 'i', 2.0)]),
        (
            "ami mam, 4 modes",
            &[("fidelity", 'i', 3.0), ("modes", 'i', 4.0)],
        ),
    ];
    let counts: Vec<(&str, usize)> = cases
        .iter()
        .map(|(name, p)| (*name, mechanism_allocations(p, &extra)))
        .collect();
    assert!(
        counts.iter().all(|(_, n)| *n == 0),
        "allocations in 100 set/step/get cycles: {counts:?}"
    );
}
