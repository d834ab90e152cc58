//! What the shared set-up of a [`MechanismModel`] holds in memory: the
//! bytes of every table built so far (allocated capacity, not length), per
//! table set and per grid point, against the matrices the fidelity must
//! hold — M0, C0, K0 (n×n each) on the grid, what the perturbation method
//! integrates (issue 12: "the tables of one instance ≤ 2× the bytes of the
//! matrices they must hold").
//!
//! Contract: reads the model's caches (locks them briefly); allocates the
//! returned list only; never fails (a poisoned cache is reported empty).

use crate::ltv::data::Table;
use crate::perturbation::linearize::{Series, Tables};

use super::model::MechanismModel;

/// One table set of the shared set-up.
#[derive(Clone, Debug, PartialEq)]
pub struct TableBytes {
    /// What it is, e.g. "linearisation tables", "AMI: LTV data".
    pub name: String,
    /// Allocated bytes [B].
    pub bytes: usize,
    /// Grid points it spans.
    pub points: usize,
}

impl TableBytes {
    /// Bytes per grid point [B].
    pub fn per_point(&self) -> f64 {
        self.bytes as f64 / self.points.max(1) as f64
    }
}

fn series(s: &Series) -> usize {
    8 * s.data.capacity()
}

fn table(t: &Table) -> usize {
    8 * t.data.capacity()
}

fn tables(t: &Tables) -> usize {
    [
        &t.m, &t.c, &t.g, &t.n0, &t.sigma, &t.u0, &t.tau0, &t.rm, &t.rc, &t.rk, &t.x0, &t.dfx,
    ]
    .iter()
    .map(|s| series(s))
    .sum::<usize>()
        + 8 * (t.d.capacity() + t.kee.capacity())
}

impl MechanismModel {
    /// The table sets the scene's own physics variant holds so far (the
    /// linearisation tables, the frequency tables, and per AMI
    /// configuration its LTV data, modal track and the reduced models,
    /// mode-acceleration operators and output maps built on it).
    pub fn table_bytes(&self) -> Vec<TableBytes> {
        let mut out = Vec::new();
        if let Ok(s) = self.set_up.lock() {
            for t in &s.tables {
                out.push(TableBytes {
                    name: "linearisation tables (M0, C0, G0, N0, σ0, u0, τ0, output rows, x0)"
                        .into(),
                    bytes: tables(t),
                    points: t.len(),
                });
            }
            for (t, _, _, m) in &s.modes {
                out.push(TableBytes {
                    name: "frequency table ω²".into(),
                    bytes: 8 * m.omega2.capacity(),
                    points: t.len(),
                });
            }
        }
        if let Ok(c) = self.ami_cache.lock() {
            for a in c.iter() {
                let d = &a.tables.data;
                let nt = d.t.len();
                let ltv = [&d.mass, &d.damping, &d.stiffness, &d.input, &d.output]
                    .iter()
                    .map(|t| table(t))
                    .sum::<usize>()
                    + d.excitation.as_ref().map_or(0, table)
                    + d.nominal.as_ref().map_or(0, table)
                    + 8 * d.t.capacity();
                // (M0, C0, K0 are formed from the linearisation tables on
                // demand where the tables hold `matrices`: then only B, Cy, s)
                let name = if a.tables.matrices.is_some() {
                    "AMI: LTV data (B, Cy, s; M, C, K on demand)"
                } else {
                    "AMI: LTV data (M, C, K, B, Cy, s)"
                };
                out.push(TableBytes {
                    name: name.into(),
                    bytes: ltv,
                    points: nt,
                });
                let tr = &a.track;
                out.push(TableBytes {
                    name: "AMI: modal track (Φ and ω² of every mode)".into(),
                    bytes: 8
                        * (tr.phi.capacity()
                            + tr.phid.capacity()
                            + tr.phidd.capacity()
                            + tr.omega2.capacity()),
                    points: tr.t.len(),
                });
                for (key, model, mam, map) in a.built_parts() {
                    let reduced = [
                        &model.phi,
                        &model.phi_d,
                        &model.phi_dd,
                        &model.mass,
                        &model.damping,
                        &model.stiffness,
                        &model.omega2,
                    ]
                    .iter()
                    .map(|t| table(t))
                    .sum::<usize>()
                        + model.input.as_ref().map_or(0, table)
                        + model.excitation.as_ref().map_or(0, table);
                    out.push(TableBytes {
                        name: format!("AMI {key}: reduced model (Φ, Φ̇, Φ̈, M̂, Ĉ, K̂, B̂ unless B has unit columns)"),
                        bytes: reduced,
                        points: nt,
                    });
                    if let Some(m) = mam {
                        out.push(TableBytes {
                            name: format!("AMI {key}: static-correction operator"),
                            bytes: m.compliance.as_ref().map_or(0, table)
                                + table(&m.state_map)
                                + table(&m.input)
                                + m.excitation.as_ref().map_or(0, table),
                            points: nt,
                        });
                    }
                    out.push(TableBytes {
                        name: format!("AMI {key}: output map"),
                        bytes: map.bytes(),
                        points: nt,
                    });
                }
            }
        }
        out
    }

    /// Bytes per grid point of M0, C0, K0 (3 n² doubles) [B]: what the
    /// perturbation fidelity must hold to integrate (n: the DOFs).
    pub fn matrix_bytes_per_point(&self) -> usize {
        let n = self.scene.mechanism.n_dofs();
        3 * 8 * n * n
    }
}
