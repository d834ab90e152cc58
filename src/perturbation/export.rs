//! The perturbation model along the trajectory as data (`flexplant
//! linearize SCENE --out FILE.npz|FILE.mat`).
//!
//! Sizes: n DOFs (joints first, then flexible; names in `dofs`), na
//! actuators, nf flexible DOFs, nj joint hinges (scene order), np prescribed
//! joints, nt grid times, m = na + nf inputs (δu, then σ), p = nj + Σ over
//! the output points of 2 (planar node: `P.dx`, `P.dy`) or 3 (spatial node:
//! also `P.dz`) LTV outputs. Arrays (C order; `.mat`: the same dimensions,
//! column-major data):
//!
//! | array | shape | meaning |
//! |---|---|---|
//! | `t` | (nt,) | grid t_i = t0 + i·grid [s] |
//! | `M0` | (nt, n, n) | mass matrix ∂R/∂q̈ |
//! | `C0` | (nt, n, n) | velocity sensitivity ∂R/∂q̇ − D0 (Coriolis, gyroscopic) |
//! | `D0` | (n, n) | structural damping (constant) |
//! | `Kee` | (n, n) | structural stiffness Kεε (constant) |
//! | `G0`, `N0` | (nt, n, n) | geometric and dynamic stiffening |
//! | `K0` | (nt, n, n) | Kεε + G0 + N0 |
//! | `sigma0` | (nt, n) | nominal internal excitation σεm0 on the flexible DOFs (0 on joints) |
//! | `u0` | (nt, na) | feedforward torques [N m] |
//! | `Mee0` | (nt, na, na) | nominal joint-space mass matrix M̄ee0 (joint block of M0) |
//! | `tau0` | (nt, np) | nominal reactions of the prescribed joints [N m] |
//! | `Bu`, `Bsigma` | (n, na), (n, nf) | input matrices of δu and σ |
//! | `Kp` | (na,) | proportional gains inside the plant [N m/rad] used in `K` |
//! | `M`, `C`, `K` | (nt, n, n) | the chosen stiffening variant: M = M0, C = C0·[velocity] + D0, K = Kεε + N0·[dynamic] + G0·[geometric] + diag(Kp); quasi-static variants zero the flexible rows/columns of M and C |
//! | `B` | (n, m) | [Bu Bsigma] |
//! | `s` | (nt, n) | σεm0 if internal excitation is on, else 0 |
//! | `Cy` | (nt, p, n) | outputs y = Cy δq [rad, m]: `de[i]` per joint hinge, then `P.dx`, `P.dy` (and `P.dz` for a spatial node) per output point |
//! | `Cdtau_q`, `Cdtau_qd`, `Cdtau_qdd` | (nt, nj, n) | `dtau[i]` = Cdtau_q δq + Cdtau_qd δq̇ + Cdtau_qdd δq̈ + Ddtau [δu; σ] |
//! | `Ddtau` | (nj, m) | feedthrough of `dtau` (δu of an actuated joint) |
//! | `dof_kind` | (n,) | 0 joint, 1 flexible |
//! | `actuated_dof`, `flexible_dof` | (na,), (nf,) | 0-based DOF index of each actuator / `sigma[j]` |
//!
//! Names: `.npz` member `names.json` (`dofs`, `inputs`, `outputs`,
//! `dtau`, with units, the stiffening variant, the scene); `.mat` char
//! matrices `dof_names`, `input_names`, `output_names`, `dtau_names` and
//! `stiffening`. The arrays `t, M, C, K, B, Cy, s` are those an LTV plant
//! (`kind = "ltv"`) reads: M δq̈ + C δq̇ + K δq = B [δu; σ] + s, y = Cy δq,
//! the perturbation fidelity's equations, its matrices interpolated linearly
//! between grid times as there. The LTV outputs equal the perturbation
//! fidelity's `de[i]` at every time and `P.dx`, `P.dy`, `P.dz` on the grid (the
//! fidelity interpolates the output rows in the frame of the first joint and
//! rotates them by e0(t); the LTV plant interpolates the rotated rows).

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::path::Path;

use crate::engine::element::ElementModel;
use crate::engine::model::DofKind;
use crate::engine::scene::MechanismScene;
use crate::mat::MatValue;
use crate::npz::NpyArray;

use super::linearize::{JointRole, Linearizer, PerturbationError, Tables};
use super::Stiffening;

/// What to export.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportOptions {
    /// Variant of the LTV view `M`, `C`, `K`.
    pub stiffening: Stiffening,
    /// Kp per actuator [N m/rad] added to `K` (0: joints free).
    pub kp: Vec<f64>,
    /// `s` = σεm0 (true) or 0.
    pub internal_excitation: bool,
    /// Grid step [s] and end time [s] covered.
    pub grid: f64,
    pub t_end: f64,
}

/// A name with its unit (FMI unit string).
#[derive(Clone, Debug, PartialEq)]
pub struct Named {
    pub name: String,
    pub unit: String,
}

/// The exported linearisation: named arrays and the names of DOFs, inputs
/// and outputs (see the module table).
#[derive(Clone, Debug, PartialEq)]
pub struct Linearization {
    pub scene: String,
    pub stiffening: Stiffening,
    pub arrays: Vec<(String, NpyArray)>,
    pub dofs: Vec<Named>,
    pub inputs: Vec<Named>,
    pub outputs: Vec<Named>,
    pub dtau: Vec<Named>,
}

fn series_3d(s: &super::linearize::Series, nt: usize, a: usize, b: usize) -> NpyArray {
    NpyArray::new(vec![nt, a, b], s.data[..nt * a * b].to_vec())
}

impl Linearization {
    /// Linearise the scene on the grid of `opts` and export.
    pub fn build(
        scene: &MechanismScene,
        opts: &ExportOptions,
    ) -> Result<Linearization, PerturbationError> {
        let mut lin = Linearizer::new(scene)?;
        let tab = Tables::build(&mut lin, 0.0, opts.grid, opts.t_end)?;
        Linearization::from_tables(scene, &lin, &tab, opts)
    }

    /// Export tables built already.
    pub fn from_tables(
        scene: &MechanismScene,
        lin: &Linearizer,
        tab: &Tables,
        opts: &ExportOptions,
    ) -> Result<Linearization, PerturbationError> {
        let mech = &*lin.mech;
        let n = tab.n;
        let nt = tab.len();
        let na = mech.n_actuators();
        if opts.kp.len() != na {
            return Err(PerturbationError(format!(
                "{} gains Kp given (expected one per actuator: {na})",
                opts.kp.len()
            )));
        }
        let dofs = mech.dofs();
        let flexible: Vec<usize> = (0..n)
            .filter(|&k| dofs[k].kind == DofKind::Flexible)
            .collect();
        let nf = flexible.len();
        let act = mech.actuated_joints().to_vec();
        let joints = &lin.nominal.joints;
        let nj = joints.len();
        let np_presc = mech.n_prescribed();
        let m_in = na + nf;
        let npts = mech.outputs().len();
        // per output point: its first row in y and its number of rows (2, or
        // 3 with P.dz for a spatial node)
        let has_z = crate::engine::output::z_columns(mech);
        let point_rows: Vec<(usize, usize)> = has_z
            .iter()
            .scan(nj, |at, &z| {
                let rows = if z { 3 } else { 2 };
                *at += rows;
                Some((*at - rows, rows))
            })
            .collect();
        let p_out = nj + point_rows.iter().map(|r| r.1).sum::<usize>();
        let terms = opts.stiffening.terms();
        let mut kp_dof = vec![0.0; n];
        for (a, &k) in act.iter().enumerate() {
            kp_dof[k] = opts.kp[a];
        }
        let is_flex = |k: usize| dofs[k].kind == DofKind::Flexible;

        let t: Vec<f64> = (0..nt).map(|i| tab.time(i)).collect();
        let nn = n * n;
        let mut k0 = vec![0.0; nt * nn];
        let (mut mv, mut cv, mut kv) = (vec![0.0; nt * nn], vec![0.0; nt * nn], vec![0.0; nt * nn]);
        for i in 0..nt {
            let (m, g, n0) = (tab.m.at(i), tab.g.at(i), tab.n0.at(i));
            // the variant's damping, as the AMI forms it, zero where M is
            let cvi = &mut cv[i * nn..(i + 1) * nn];
            super::modes::variant_damping(tab, i, terms, cvi);
            for r in 0..n {
                for s in 0..n {
                    let e = r * n + s;
                    let o = i * nn + e;
                    k0[o] = tab.kee[e] + g[e] + n0[e];
                    let quasi = !terms.flexible_dynamics && (is_flex(r) || is_flex(s));
                    if quasi {
                        cvi[e] = 0.0;
                    } else {
                        mv[o] = m[e];
                    }
                }
            }
            // the variant's stiffness, summed as the perturbation fidelity does
            super::modes::variant_stiffness(tab, i, terms, &kp_dof, &mut kv[i * nn..(i + 1) * nn]);
        }
        let mut mee = vec![0.0; nt * na * na];
        for i in 0..nt {
            let m = tab.m.at(i);
            for (a, &ka) in act.iter().enumerate() {
                for (b, &kb) in act.iter().enumerate() {
                    mee[(i * na + a) * na + b] = m[ka * n + kb];
                }
            }
        }
        let mut bu = vec![0.0; n * na];
        for (a, &k) in act.iter().enumerate() {
            bu[k * na + a] = 1.0;
        }
        let mut bs = vec![0.0; n * nf];
        for (j, &k) in flexible.iter().enumerate() {
            bs[k * nf + j] = 1.0;
        }
        let mut b = vec![0.0; n * m_in];
        for r in 0..n {
            b[r * m_in..r * m_in + na].copy_from_slice(&bu[r * na..(r + 1) * na]);
            b[r * m_in + na..(r + 1) * m_in].copy_from_slice(&bs[r * nf..(r + 1) * nf]);
        }
        let s: Vec<f64> = if opts.internal_excitation {
            tab.sigma.data[..nt * n].to_vec()
        } else {
            vec![0.0; nt * n]
        };
        // outputs: de rows, then P.dx, P.dy (P.dz) rotated back from the
        // joint frame
        let mut cy = vec![0.0; nt * p_out * n];
        for i in 0..nt {
            let base = i * p_out * n;
            for (c, j) in joints.iter().enumerate() {
                if let JointRole::Actuated { dof, .. } = j.role {
                    cy[base + c * n + dof] = 1.0;
                }
            }
            // δr_P = δr_J + R(e0_J) δl (tables: x, y, z rows per point,
            // then the joint node's; OutputGeometry)
            let dfx = tab.dfx.at(i);
            let angle = lin.frame_angle(t[i]);
            let row = |r: usize, q: usize| [0, 1, 2].map(|c| dfx[(3 * r + c) * n + q]);
            for (k, &(first, rows)) in point_rows.iter().enumerate() {
                for q in 0..n {
                    let (drj, dl) = (row(npts, q), row(k, q));
                    let o = lin.geometry.rotate(angle, dl);
                    for c in 0..rows {
                        cy[base + (first + c) * n + q] = drj[c] + o[c];
                    }
                }
            }
        }
        // dtau rows
        let (mut dq, mut dqd, mut dqdd) = (
            vec![0.0; nt * nj * n],
            vec![0.0; nt * nj * n],
            vec![0.0; nt * nj * n],
        );
        let mut ddtau = vec![0.0; nj * m_in];
        for (c, j) in joints.iter().enumerate() {
            match j.role {
                JointRole::Prescribed { index } => {
                    for i in 0..nt {
                        let (rk, rc, rm) = (tab.rk.at(i), tab.rc.at(i), tab.rm.at(i));
                        for q in 0..n {
                            let o = (i * nj + c) * n + q;
                            dq[o] = rk[index * n + q];
                            if terms.flexible_dynamics || !is_flex(q) {
                                dqd[o] = rc[index * n + q];
                                dqdd[o] = rm[index * n + q];
                            }
                        }
                    }
                }
                JointRole::Actuated { actuator, dof } => {
                    for i in 0..nt {
                        dq[(i * nj + c) * n + dof] = -opts.kp[actuator];
                    }
                    ddtau[c * m_in + actuator] = 1.0;
                }
            }
        }
        let arr = |shape: Vec<usize>, data: Vec<f64>| NpyArray::new(shape, data);
        let arrays = vec![
            ("t", arr(vec![nt], t)),
            ("M0", series_3d(&tab.m, nt, n, n)),
            ("C0", series_3d(&tab.c, nt, n, n)),
            ("D0", arr(vec![n, n], tab.d.clone())),
            ("Kee", arr(vec![n, n], tab.kee.clone())),
            ("G0", series_3d(&tab.g, nt, n, n)),
            ("N0", series_3d(&tab.n0, nt, n, n)),
            ("K0", arr(vec![nt, n, n], k0)),
            (
                "sigma0",
                arr(vec![nt, n], tab.sigma.data[..nt * n].to_vec()),
            ),
            ("u0", arr(vec![nt, na], tab.u0.data[..nt * na].to_vec())),
            ("Mee0", arr(vec![nt, na, na], mee)),
            (
                "tau0",
                arr(vec![nt, np_presc], tab.tau0.data[..nt * np_presc].to_vec()),
            ),
            ("Bu", arr(vec![n, na], bu)),
            ("Bsigma", arr(vec![n, nf], bs)),
            ("Kp", arr(vec![na], opts.kp.clone())),
            ("M", arr(vec![nt, n, n], mv)),
            ("C", arr(vec![nt, n, n], cv)),
            ("K", arr(vec![nt, n, n], kv)),
            ("B", arr(vec![n, m_in], b)),
            ("s", arr(vec![nt, n], s)),
            ("Cy", arr(vec![nt, p_out, n], cy)),
            ("Cdtau_q", arr(vec![nt, nj, n], dq)),
            ("Cdtau_qd", arr(vec![nt, nj, n], dqd)),
            ("Cdtau_qdd", arr(vec![nt, nj, n], dqdd)),
            ("Ddtau", arr(vec![nj, m_in], ddtau)),
            (
                "dof_kind",
                arr(
                    vec![n],
                    (0..n).map(|k| if is_flex(k) { 1.0 } else { 0.0 }).collect(),
                ),
            ),
            (
                "actuated_dof",
                arr(vec![na], act.iter().map(|&k| k as f64).collect()),
            ),
            (
                "flexible_dof",
                arr(vec![nf], flexible.iter().map(|&k| k as f64).collect()),
            ),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let named = |name: String, unit: &str| Named {
            name,
            unit: unit.to_string(),
        };
        let elem_unit = |k: usize| {
            mech.elements()[dofs[k].element.0]
                .kind
                .stress_unit(dofs[k].local)
        };
        let dof_list = dofs
            .iter()
            .map(|d| {
                let el = &mech.elements()[d.element.0].name;
                let unit = match d.kind {
                    DofKind::Joint { .. } => "rad",
                    DofKind::Flexible => {
                        mech.elements()[d.element.0].kind.deformation_unit(d.local)
                    }
                };
                named(
                    format!("{} ({el}, deformation {})", d.name, d.local + 1),
                    unit,
                )
            })
            .collect();
        let mut inputs: Vec<Named> = (0..na)
            .map(|a| named(format!("du[{}]", a + 1), "N.m"))
            .collect();
        inputs.extend(
            flexible
                .iter()
                .enumerate()
                .map(|(j, &k)| named(format!("sigma[{}]", j + 1), elem_unit(k))),
        );
        let mut outputs: Vec<Named> = (0..nj)
            .map(|c| named(format!("de[{}]", c + 1), "rad"))
            .collect();
        for (o, &(_, rows)) in mech.outputs().iter().zip(&point_rows) {
            for c in ["dx", "dy", "dz"].iter().take(rows) {
                outputs.push(named(format!("{}.{c}", o.name), "m"));
            }
        }
        let dtau = (0..nj)
            .map(|c| named(format!("dtau[{}]", c + 1), "N.m"))
            .collect();
        Ok(Linearization {
            scene: scene.name.clone(),
            stiffening: opts.stiffening,
            arrays,
            dofs: dof_list,
            inputs,
            outputs,
            dtau,
        })
    }

    /// The array `name` (panics if absent: the names are the module's table).
    pub fn array(&self, name: &str) -> &NpyArray {
        &self
            .arrays
            .iter()
            .find(|(k, _)| k == name)
            .unwrap_or_else(|| panic!("no exported array `{name}`"))
            .1
    }

    /// `names.json` of the `.npz`.
    pub fn names_json(&self) -> String {
        let list = |v: &[Named]| {
            let items: Vec<String> = v
                .iter()
                .map(|x| {
                    format!(
                        "{{\"name\": {}, \"unit\": {}}}",
                        json_string(&x.name),
                        json_string(&x.unit)
                    )
                })
                .collect();
            format!("[{}]", items.join(", "))
        };
        format!(
            "{{\"layout\": \"flexplant linearize 1\", \"scene\": {}, \"stiffening\": {},\n \"dofs\": {},\n \"inputs\": {},\n \"outputs\": {},\n \"dtau\": {}}}\n",
            json_string(&self.scene),
            json_string(self.stiffening.name()),
            list(&self.dofs),
            list(&self.inputs),
            list(&self.outputs),
            list(&self.dtau)
        )
    }

    /// Write the `.npz` (arrays and `names.json`).
    pub fn write_npz(&self, path: &Path) -> Result<(), String> {
        let arrays: Vec<(&str, &NpyArray)> =
            self.arrays.iter().map(|(k, v)| (k.as_str(), v)).collect();
        let json = self.names_json();
        crate::npz::write_npz_with_files(path, &arrays, &[("names.json", json.as_bytes())])
            .map_err(|e| e.to_string())
    }

    /// Write the level 5 `.mat` (arrays and the name matrices).
    pub fn write_mat(&self, path: &Path) -> Result<(), String> {
        let mut vars: Vec<(&str, MatValue)> = self
            .arrays
            .iter()
            .map(|(k, v)| (k.as_str(), MatValue::Double(v.clone())))
            .collect();
        let names = |v: &[Named]| MatValue::Text(v.iter().map(|x| x.name.clone()).collect());
        vars.push(("dof_names", names(&self.dofs)));
        vars.push(("input_names", names(&self.inputs)));
        vars.push(("output_names", names(&self.outputs)));
        vars.push(("dtau_names", names(&self.dtau)));
        vars.push((
            "stiffening",
            MatValue::Text(vec![self.stiffening.name().to_string()]),
        ));
        crate::mat::write_mat(path, &vars)
    }

    /// An LTV scene (`kind = "ltv"`) reading the exported `.npz` `data_file`
    /// (relative to the scene): inputs `du[i]`, `sigma[j]`, outputs `de[i]`,
    /// `P.dx`, `P.dy` (`P.dz`), generalised-α with `max_step` [s] and `rho_inf`, the
    /// default experiment [0, t_end] at `step` [s].
    pub fn ltv_scene(
        &self,
        data_file: &str,
        max_step: f64,
        rho_inf: f64,
        t_end: f64,
        step: f64,
    ) -> String {
        let mut s = format!(
            "# LTV plant of the perturbation model of `{scene}` ({st}), written by flexplant linearize.\n\
             [plant]\nkind = \"ltv\"\ndata = {data}\nname = {name}\n\
             description = \"Perturbation model of {scene} along its nominal trajectory ({st} variant)\"\n\
             # the LTV arrays of the export; the other arrays are ignored\n\
             arrays = {{ M = \"M\", C = \"C\", K = \"K\", B = \"B\", Cy = \"Cy\", s = \"s\" }}\n\n\
             [integrator]\nmax_step = {max_step:e}\nrho_inf = {rho_inf}\n\n\
             [experiment]\nstart_time = 0.0\nstop_time = {t_end:e}\nstep_size = {step:e}\n",
            scene = self.scene,
            st = self.stiffening.name(),
            data = toml_string(data_file),
            name = toml_string(&format!("{}_ltv", self.scene)),
        );
        for i in &self.inputs {
            s += &format!(
                "\n[[inputs]]\nname = {}\nunit = {}\n",
                toml_string(&i.name),
                toml_string(&i.unit)
            );
        }
        for o in &self.outputs {
            s += &format!(
                "\n[[outputs]]\nname = {}\nunit = {}\n",
                toml_string(&o.name),
                toml_string(&o.unit)
            );
        }
        s
    }
}

fn json_string(s: &str) -> String {
    let mut o = String::with_capacity(s.len() + 2);
    o.push('"');
    for c in s.chars() {
        match c {
            '"' => o.push_str("\\\""),
            '\\' => o.push_str("\\\\"),
            c if (c as u32) < 0x20 => o.push_str(&format!("\\u{:04x}", c as u32)),
            c => o.push(c),
        }
    }
    o.push('"');
    o
}

fn toml_string(s: &str) -> String {
    json_string(s)
}
