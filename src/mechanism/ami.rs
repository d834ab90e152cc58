//! The `ami` fidelity of the mechanism FMU: Adaptive Modal Integration
//! ([`crate::ami`]) of the perturbation tables (the exact nominal
//! joint-space dynamics of the controller interface, `Mee[i,j]`, `u0[i]`:
//! [`crate::perturbation::nominal`]).
//!
//! Pipeline (built once per model configuration and shared by instances via
//! `Arc`, see [`AmiShared::build`]):
//!
//! 1. [`ami_tables`] — the perturbation LTV of the chosen [`Stiffening`] on
//!    the table grid: M = M0, C = C0·[velocity] + D0,
//!    K = Kεε + N0·[dynamic] + G0·[geometric] + diag(Kp), formed per grid
//!    point on demand from the linearisation tables ([`VariantMatrices`]:
//!    not held a second time), and as an [`LtvData`] B = [joint columns of
//!    δu_d | flexible columns of σ_in], s = σεm0 (if `internalExcitation`);
//! 2. the modal set ([`modal_set`], in [`ami_tables`]): all DOFs when every
//!    joint DOF carries a Kp > 0 (or there are no joint DOFs: prescribed
//!    joints), else the flexible DOFs only, the joints staying physical
//!    (module doc of [`crate::ami`]);
//! 3. [`crate::ami::AmiTables::analyse`] — tracked modes along the grid;
//! 4. per instance, the basis of [`StaticShapes::select`]
//!    ([`augment_static`]): with the joints physical and `modeCorrection =
//!    acceleration` or `excitation`, the n modes plus the static correction
//!    vectors K_S,εε⁻¹ M0,εe of the joint coupling (module doc of
//!    [`crate::ami`], "Static correction of the joint coupling"), so that
//!    `modes = n` integrates n + (number of joint DOFs) modal coordinates;
//!    with Kp inside the plant (every DOF modal) and `modeCorrection =
//!    acceleration`, the n modes plus the load-dependent Ritz vectors of
//!    the actuators, (K_S⁻¹ M0)^j K_S⁻¹ B_a for j = 0, 1, 2 (n + 3 × the
//!    number of actuators coordinates, at most all), with the output of the
//!    excitation correction: the truncated modes' response to δu is
//!    integrated, not fed through (MAM's δq_S = K0,SS⁻¹ (r − …)_S has a
//!    direct feed-through δu → δe, unstable in a sampled derivative loop).
//!
//! Per instance, [`AmiCore`] integrates the modal LTV and maps δq (MDM or
//! MAM), δq̇, δq̈ (MDM) into the perturbation state, so that every output is
//! formed by the same code as in the `perturbation` fidelity
//! ([`Perturbation::sample`]).
//!
//! Stepping ([`AmiCore::step`]): the communication step is the plant's one
//! loop with rollback ([`crate::plant::step`], as for the `perturbation`
//! and `nonlinear` fidelities) over the modal sub-steps of
//! [`AmiIntegrator::step`]: z̈ re-solved at an input jump, a singular or
//! non-finite sub-step rolled back to the last good one (Discard at its
//! time). The validity bounds × `maxDeviation` are checked at the
//! communication point only (on δq reconstructed from the modal state,
//! when the bound of the output map does not exclude a violation); a
//! violation undoes the whole step to the start the loop kept (t, z̈
//! consistent with the held inputs) and is a Discard at t naming the mode
//! count.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::sync::Arc;
use std::time::Instant;

use crate::ami::{
    AmiConfig, AmiIntegrator, AmiTables, Correction, GridMatrices, Matrix, ModalTrack,
    TrackEventKind,
};
use crate::engine::model::{DofKind, Mechanism};
use crate::integrator::GenAlphaParams;
use crate::ltv::data::{GridPoint, LtvData, Table};
use crate::plant::StepError;

use crate::perturbation::linearize::Tables;
use crate::perturbation::modes::{variant_damping, variant_stiffness, ModeTable};
use crate::perturbation::solver::{Config, Outputs, Perturbation};
use crate::perturbation::Terms;

use super::model::AmiCache;
use super::{Core, Key};

/// The configuration the shared AMI tables depend on (not the mode count,
/// correction or frozen flag: those only select from the shared track).
#[derive(Clone, Debug, PartialEq)]
pub struct AmiKey {
    pub stiffening: crate::perturbation::Stiffening,
    /// Kp per actuator [N m/rad].
    pub kp: Vec<f64>,
    pub internal_excitation: bool,
    /// Grid step [s], first and last grid time [s].
    pub grid: f64,
    pub t0: f64,
    pub t_last: f64,
}

/// The modal LTV data and the tracked modes of one [`AmiKey`].
pub struct AmiShared {
    pub key: AmiKey,
    pub tables: Arc<AmiTables>,
    pub track: ModalTrack,
    /// Wall time of building the LTV data and the modal analysis [s].
    pub analysis_seconds: f64,
    /// Integrators built on these tables per (modes, correction, frozen):
    /// their immutable parts, reused by later instances.
    built: std::sync::Mutex<Vec<BuiltIntegrator>>,
}

/// (modes, correction, frozen), the integrator's configuration, its parts
/// and its output map.
type BuiltIntegrator = (
    (usize, Correction, bool),
    AmiConfig,
    Arc<crate::ami::ReducedModel>,
    Option<Arc<crate::ami::mam::MamOperator>>,
    Arc<OutputMap>,
);

/// The output rows of the perturbation ([`Perturbation::output_rows_at`])
/// as a map of the modal state x = (z, ż, z̈, u, 1), so that an AMI step
/// forms only those rows instead of δq, δq̇, δq̈ (r reduced coordinates, m
/// inputs, nx = 3r + m + 1).
///
/// With δq = Q_q(t) x, δq̇ = Q_q̇(t) x, δq̈ = Q_q̈(t) x (MDM: Q_q = [T 0 0 0 0],
/// Q_q̇ = [Ṫ T 0 0 0], Q_q̈ = [T̈ 2Ṫ T 0 0]; MAM: the modal rows of Q_q are
/// [A_z A_ż A_z̈ G B_S G s_S] of [`crate::ami::mam::MamOperator`]) and the
/// rows y = C_q δq + C_q̇ δq̇ + C_q̈ δq̈, where every C and Q is interpolated
/// linearly on the same grid (weight w in [t_k, t_k+1]), the product is the
/// quadratic y = (P_k + w a1_k + w² a2_k) x with P_kl = Σ_v C_v,k Q_v,l,
/// X_k = P_k,k+1 + P_k+1,k, a1 = X − 2P_kk, a2 = P_kk + P_k+1,k+1 − X:
/// the same rows as the full reconstruction, up to round-off, at every t.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputMap {
    /// Output rows, state length nx.
    pub rows: usize,
    pub nx: usize,
    /// The entries of x whose coefficients can be nonzero on the grid
    /// (ascending; the others, e.g. ż, z̈ and u of the excitation
    /// correction in a loop that reads no δq̇, δq̈ rows, are left out of
    /// `coef` and of every output).
    cols: Vec<usize>,
    /// Per grid record k: a0 = P_kk, a1, a2 (each |cols| × rows, entry
    /// c·rows + l for x_cols[c]; the last record has a1 = a2 = 0).
    coef: Vec<f64>,
    /// The blocks of x: z, ż, z̈, u, 1 (start offsets, then nx).
    blocks: [usize; 6],
    /// ρ_a,B = max over the grid of ‖block B of row a of Q_q‖₂ (n × 5):
    /// |δq_a(t)| ≤ Σ_B ρ_a,B ‖x_B‖₂ at every t (an interpolated row is a
    /// convex combination of two grid rows).
    pub rho: Vec<f64>,
}

/// One grid point of [`OutputMap::build`]: the output rows C_q, C_q̇, C_q̈
/// (rows×n) and whether each has a nonzero, the maps Q_q, Q_q̇, Q_q̈ of the
/// state transposed (nx×n) and, per Q_v, its columns that are not zero.
struct OutputPoint {
    c: [Vec<f64>; 3],
    c_used: [bool; 3],
    /// T, Ṫ, T̈ of the grid point (n×r; Ṫ, T̈ only where needed).
    tb: [Vec<f64>; 3],
    qt: [Vec<f64>; 3],
    cols: [Vec<usize>; 3],
}

impl OutputMap {
    /// The map of `pert`'s output rows for the integrator's reduced model
    /// (MAM operator if `Some`) on the `nt` grid points of its tables, m
    /// inputs, built in contiguous chunks on the available cores. Error: a
    /// worker thread panicked.
    pub fn build(
        pert: &Perturbation,
        model: &crate::ami::ReducedModel,
        mam: Option<&crate::ami::mam::MamOperator>,
        m_in: usize,
        nt: usize,
    ) -> Result<OutputMap, String> {
        let (n, r) = (model.n, model.r);
        let nx = 3 * r + m_in + 1;
        let rows = pert.output_row_count();
        let blocks = [0, r, 2 * r, 3 * r, 3 * r + m_in, nx];
        let len = rows * nx;
        // the columns of x whose coefficients can be nonzero somewhere on
        // the grid (a superset: z always; ż, z̈ where some C_q̇, C_q̈ row
        // is; MAM's columns where its tables are), the only ones stored (a
        // column of zeros adds ±0 to outputs that start at +0: leaving it
        // out keeps the bits); and which of C_q, C_q̇, C_q̈ has a nonzero
        // somewhere (the state maps Q_v of the others are never formed: the
        // products skip a C_v that is zero at its point)
        let mut needed = [true, false, false];
        let cols: Vec<usize> = {
            let mut used = vec![false; nx];
            used[..r].fill(true);
            let [mut cq, mut cqd, mut cqdd] = std::array::from_fn(|_| vec![0.0; rows * n]);
            for k in 0..nt {
                pert.output_rows_at(k, &mut cq, &mut cqd, &mut cqdd);
                if cqd.iter().any(|&v| v != 0.0) {
                    used[..2 * r].fill(true);
                    needed[1] = true;
                }
                if cqdd.iter().any(|&v| v != 0.0) {
                    used[..3 * r].fill(true);
                    needed[2] = true;
                }
            }
            if let Some(op) = mam {
                let mut mark = |tab: &crate::ltv::data::Table, width: usize, at: usize| {
                    for row in tab.data.chunks_exact(width.max(1)) {
                        for (u, &v) in used[at..at + width].iter_mut().zip(row) {
                            *u |= v != 0.0;
                        }
                    }
                };
                mark(&op.state_map, op.state_cols, 0);
                mark(&op.input, m_in, 3 * r);
                if let Some(e) = &op.excitation {
                    used[nx - 1] |= e.data.iter().any(|&v| v != 0.0);
                }
            }
            (0..nx).filter(|&j| used[j]).collect()
        };
        // grid point k's rows C_v (rows×n each) and the state maps Q_v that
        // are `needed`, stored transposed (nx×n each), with the columns of
        // Q_v that are not exactly zero (none for the others)
        let fill = |k: usize, pt: &mut OutputPoint| {
            let [cq, cqd, cqdd] = &mut pt.c;
            pert.output_rows_at(k, cq, cqd, cqdd);
            for (used, c) in pt.c_used.iter_mut().zip(&pt.c) {
                *used = c.iter().any(|&x| x != 0.0);
            }
            // the grid slices (`Table::value` at w = 0)
            let used = if needed[2] {
                3
            } else if needed[1] {
                2
            } else {
                1
            };
            for (v, b) in pt.tb.iter_mut().enumerate().take(used) {
                model.basis_slice_into(v, k, b);
            }
            let [b0, b1, b2] = &pt.tb;
            let qt = &mut pt.qt;
            for (qv, _) in qt.iter_mut().zip(needed).filter(|q| q.1) {
                qv.fill(0.0);
            }
            let [q0, q1, q2] = qt;
            for a in 0..n {
                for i in 0..r {
                    let e = a * r + i;
                    q0[i * n + a] = b0[e];
                }
            }
            if needed[1] {
                for a in 0..n {
                    for i in 0..r {
                        let e = a * r + i;
                        q1[i * n + a] = b1[e];
                        q1[(r + i) * n + a] = b0[e];
                    }
                }
            }
            if needed[2] {
                for a in 0..n {
                    for i in 0..r {
                        let e = a * r + i;
                        q2[i * n + a] = b2[e];
                        q2[(r + i) * n + a] = 2.0 * b1[e];
                        q2[(2 * r + i) * n + a] = b0[e];
                    }
                }
            }
            if let Some(op) = mam {
                // MAM's entries in the stored columns (the others are zero
                // on the whole grid)
                let (sm, inp) = (op.state_map.slice(k), op.input.slice(k));
                let exc = op.excitation.as_ref().map(|e| e.slice(k));
                let sc = op.state_cols;
                for (si, &a) in model.modal.iter().enumerate() {
                    for &j in &cols {
                        q0[j * n + a] = if j < sc {
                            sm[si * sc + j]
                        } else if j < 3 * r {
                            0.0
                        } else if j < nx - 1 {
                            inp[si * m_in + j - 3 * r]
                        } else {
                            exc.map_or(0.0, |e| e[si])
                        };
                    }
                }
            }
            // (a column outside `cols` is zero at every point)
            for ((qv, cols_v), need) in qt.iter().zip(pt.cols.iter_mut()).zip(needed) {
                cols_v.clear();
                if !need {
                    continue;
                }
                cols_v.extend(
                    cols.iter()
                        .copied()
                        .filter(|&j| qv[j * n..(j + 1) * n].iter().any(|&x| x != 0.0)),
                );
            }
        };
        let new_point = || OutputPoint {
            c: std::array::from_fn(|_| vec![0.0; rows * n]),
            c_used: [false; 3],
            tb: std::array::from_fn(|_| vec![0.0; n * r]),
            qt: std::array::from_fn(|_| vec![0.0; nx * n]),
            cols: std::array::from_fn(|_| Vec::with_capacity(nx)),
        };
        // out += Σ_v C_v Q_v (C of `pc`, Q of `pq`) in the coefficient
        // layout (entry j·rows + l), each entry summed over (v, a) in
        // ascending order onto its value; the exact zeros of C and of Q's
        // zero columns add ±0 to sums that start at +0 (skipped or not, the
        // same bits)
        let product = |pc: &OutputPoint, pq: &OutputPoint, out: &mut [f64]| {
            for v in 0..3 {
                if !pc.c_used[v] {
                    continue;
                }
                for &j in &pq.cols[v] {
                    let qj = &pq.qt[v][j * n..(j + 1) * n];
                    let oj = &mut out[j * rows..(j + 1) * rows];
                    for (o, cl) in oj.iter_mut().zip(pc.c[v].chunks_exact(n)) {
                        let mut acc = *o;
                        for (&c, &q) in cl.iter().zip(qj) {
                            acc += c * q;
                        }
                        *o = acc;
                    }
                }
            }
        };
        let nc = cols.len();
        let stored = rows * nc;
        // the grid points of one contiguous chunk in order, rolling (P_k,k
        // is the next point's P_k+1,k+1; a chunk's first point costs one more
        // P_k,k): their coefficients, and the largest block norms ρ over
        // them in the chunk's workspace. Each point's coefficients are the
        // same operations in any chunking: the same bit for bit
        struct Rolling {
            cur: OutputPoint,
            next: OutputPoint,
            p: Vec<f64>,
            p1: Vec<f64>,
            x: Vec<f64>,
            rho: Vec<f64>,
            at: Option<usize>,
        }
        let mut coef = vec![0.0; 3 * stored * nt];
        let chunks = crate::parallel::fill_chunks(
            nt,
            crate::parallel::default_threads(),
            [&mut coef],
            [3 * stored],
            || Rolling {
                cur: new_point(),
                next: new_point(),
                p: vec![0.0; len],
                p1: vec![0.0; len],
                x: vec![0.0; len],
                rho: vec![0.0f64; 5 * n],
                at: None,
            },
            |w, k, [block]| {
                if w.at != Some(k) {
                    fill(k, &mut w.cur);
                    w.p.fill(0.0);
                    product(&w.cur, &w.cur, &mut w.p);
                }
                for a in 0..n {
                    for b in 0..5 {
                        let norm = (blocks[b]..blocks[b + 1])
                            .map(|j| w.cur.qt[0][j * n + a] * w.cur.qt[0][j * n + a])
                            .sum::<f64>()
                            .sqrt();
                        w.rho[5 * a + b] = w.rho[5 * a + b].max(norm);
                    }
                }
                for (o, &j) in block.chunks_exact_mut(rows.max(1)).zip(&cols) {
                    o.copy_from_slice(&w.p[j * rows..(j + 1) * rows]);
                }
                if k + 1 == nt {
                    return Ok(());
                }
                fill(k + 1, &mut w.next);
                w.p1.fill(0.0);
                product(&w.next, &w.next, &mut w.p1);
                // X = C_k Q_k+1 + C_k+1 Q_k; its first term is P_k+1,k+1
                // when the rows did not change (the same operations)
                if w.next.c == w.cur.c {
                    w.x.copy_from_slice(&w.p1);
                } else {
                    w.x.fill(0.0);
                    product(&w.cur, &w.next, &mut w.x);
                }
                product(&w.next, &w.cur, &mut w.x);
                let (a1, a2) = block[stored..].split_at_mut(stored);
                let (p, p1, x) = (&w.p, &w.p1, &w.x);
                for (c, &j) in cols.iter().enumerate() {
                    for l in 0..rows {
                        let (e, f) = (c * rows + l, j * rows + l);
                        a1[e] = x[f] - 2.0 * p[f];
                        a2[e] = p[f] + p1[f] - x[f];
                    }
                }
                std::mem::swap(&mut w.cur, &mut w.next);
                std::mem::swap(&mut w.p, &mut w.p1);
                w.at = Some(k + 1);
                Ok(())
            },
            || "an AMI output-map thread panicked".to_string(),
        )?;
        let mut rho = vec![0.0f64; 5 * n];
        for w in chunks {
            for (a, b) in rho.iter_mut().zip(&w.rho) {
                *a = a.max(*b);
            }
        }
        Ok(OutputMap {
            rows,
            nx,
            cols,
            coef,
            blocks,
            rho,
        })
    }

    /// y = the output rows at `at` for the state x (length nx) into `y`
    /// (length rows). No allocation.
    pub fn apply(&self, at: GridPoint, x: &[f64], y: &mut [f64]) {
        let (rows, len) = (self.rows, self.rows * self.cols.len());
        let block = &self.coef[3 * len * at.i..3 * len * (at.i + 1)];
        let (a0, rest) = block.split_at(len);
        let (a1, a2) = rest.split_at(len);
        let (w, w2) = (at.w, at.w * at.w);
        y.fill(0.0);
        let y = &mut y[..rows];
        // a copy of the loops per row count up to 16 (constant bounds: they
        // unroll), the same operations per entry
        macro_rules! fixed {
            ($($m:literal)*) => {
                match rows {
                    $($m => if let Ok(y) = <&mut [f64; $m]>::try_from(&mut *y) {
                        return apply_columns::<$m>([a0, a1, a2], w, w2, &self.cols, x, y);
                    },)*
                    _ => {}
                }
            };
        }
        fixed!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16);
        // (slices of one column each: no bounds checks in the row loops)
        let columns = a0
            .chunks_exact(rows.max(1))
            .zip(a1.chunks_exact(rows.max(1)));
        for ((&j, (c0, c1)), c2) in self
            .cols
            .iter()
            .zip(columns)
            .zip(a2.chunks_exact(rows.max(1)))
        {
            let xj = x[j];
            if xj == 0.0 {
                continue;
            }
            if w == 0.0 {
                for (yl, &a) in y.iter_mut().zip(c0) {
                    *yl += a * xj;
                }
            } else {
                for ((yl, &a), (&b, &c)) in y.iter_mut().zip(c0).zip(c1.iter().zip(c2)) {
                    *yl += (a + w * b + w2 * c) * xj;
                }
            }
        }
    }

    /// Per block B of x, R_B = max over the DOFs a of ρ_a,B / bounds[a]
    /// [1/unit of x_B] (∞ where ρ_a,B > 0 and the bound is not positive),
    /// for the first test of [`OutputMap::within`].
    pub fn block_ratios(&self, bounds: &[f64]) -> [f64; 5] {
        let mut ratios = [0.0f64; 5];
        for (rho, &b) in self.rho.chunks_exact(5).zip(bounds) {
            for (r, &p) in ratios.iter_mut().zip(rho) {
                let q = if p == 0.0 {
                    0.0
                } else if b > 0.0 {
                    p / b
                } else {
                    f64::INFINITY
                };
                *r = r.max(q);
            }
        }
        ratios
    }

    /// True if no |δq_a| can exceed bounds[a] for the state x: x finite and
    /// Σ_B ρ_a,B ‖x_B‖₂ ≤ (1 − 1e-9) bounds[a] for every DOF a (a
    /// sufficient test; the margin covers the round-off of the computed δq).
    /// `scale`: the parameter `maxDeviation` [1] the bounds are multiplied by;
    /// `ratios`: [`OutputMap::block_ratios`] of `bounds`, first the one test
    /// Σ_B R_B ‖x_B‖₂ ≤ (1 − 2e-9) `scale` that implies every DOF's (then
    /// the DOFs one by one).
    pub fn within(&self, x: &[f64], bounds: &[f64], scale: f64, ratios: &[f64; 5]) -> bool {
        let mut norms = [0.0; 5];
        for (b, v) in norms.iter_mut().enumerate() {
            let xb = &x[self.blocks[b]..self.blocks[b + 1]];
            *v = xb.iter().map(|v| v * v).sum::<f64>().sqrt();
        }
        if !norms.iter().all(|v| v.is_finite()) {
            return false;
        }
        let s: f64 = ratios.iter().zip(&norms).map(|(r, x)| r * x).sum();
        if s <= (1.0 - 2e-9) * scale {
            return true;
        }
        self.rho.chunks_exact(5).zip(bounds).all(|(rho, &b)| {
            let s: f64 = rho.iter().zip(&norms).map(|(r, x)| r * x).sum();
            s <= (1.0 - 1e-9) * scale * b
        })
    }
}

/// [`OutputMap::apply`]'s loops for R rows: y += (a0 + w a1 + w² a2) x_j
/// column by column (columns of R entries, zero x_j skipped; w = 0: a0 only).
fn apply_columns<const R: usize>(
    [a0, a1, a2]: [&[f64]; 3],
    w: f64,
    w2: f64,
    cols: &[usize],
    x: &[f64],
    y: &mut [f64; R],
) {
    let (c0, _) = a0.as_chunks::<R>();
    let (c1, _) = a1.as_chunks::<R>();
    let (c2, _) = a2.as_chunks::<R>();
    for ((&j, (c0, c1)), c2) in cols.iter().zip(c0.iter().zip(c1)).zip(c2) {
        let xj = x[j];
        if xj == 0.0 {
            continue;
        }
        if w == 0.0 {
            for l in 0..R {
                y[l] += c0[l] * xj;
            }
        } else {
            for l in 0..R {
                y[l] += (c0[l] + w * c1[l] + w2 * c2[l]) * xj;
            }
        }
    }
}

/// The DOFs replaced by modes: every DOF if each joint DOF has Kp > 0 in
/// `kp_dof` (or there is no joint DOF), else the flexible ones.
pub fn modal_set(mech: &Mechanism, kp_dof: &[f64]) -> Vec<usize> {
    let dofs = mech.dofs();
    let joints_stiff = dofs
        .iter()
        .zip(kp_dof)
        .all(|(d, &k)| d.kind == DofKind::Flexible || k > 0.0);
    (0..dofs.len())
        .filter(|&k| joints_stiff || dofs[k].kind == DofKind::Flexible)
        .collect()
}

/// Kp on the DOFs (0 off the actuated joints).
pub(super) fn kp_on_dofs(mech: &Mechanism, kp: &[f64]) -> Vec<f64> {
    let mut kp_dof = vec![0.0; mech.n_dofs()];
    for (a, &k) in mech.actuated_joints().iter().enumerate() {
        kp_dof[k] = kp[a];
    }
    kp_dof
}

/// The perturbation LTV of `cfg` on the grid of `tab` with the modal set of
/// [`modal_set`] (module doc, steps 1 and 2): t, B and s in the
/// [`LtvData`], M0, C0, K0 formed on demand from `tab` by
/// [`VariantMatrices`] (the data's `mass`, `damping`, `stiffness` tables are
/// empty placeholders: [`AmiTables::matrices`] holds them; a full copy is
/// [`AmiTables::materialized`]).
///
/// Contract: entries equal those of the `perturbation` fidelity's system at
/// every grid time (same interpolation in between); inputs u = [δu_d (one per
/// actuator), σ_in (one per flexible DOF)]. Error for the quasi-static
/// variants (M0 is singular on the flexible DOFs: nothing to reduce).
pub fn ami_tables(mech: &Mechanism, tab: &Arc<Tables>, cfg: &Config) -> Result<AmiTables, String> {
    let terms = cfg.stiffening.terms();
    if !terms.flexible_dynamics {
        return Err(format!(
            "fidelity ami needs a stiffening variant with flexible dynamics (full, noRotation or noGeometric), not `{}`: {} has no inertia on the flexible DOFs",
            cfg.stiffening.name(),
            cfg.stiffening.description()
        ));
    }
    let n = tab.n;
    let nt = tab.len();
    let kp_dof = kp_on_dofs(mech, &cfg.kp);
    let flex: Vec<usize> = (0..n)
        .filter(|&k| mech.dofs()[k].kind == DofKind::Flexible)
        .collect();
    let na = mech.n_actuators();
    let m_in = na + flex.len();
    let mut b = vec![0.0; n * m_in];
    for (a, &k) in mech.actuated_joints().iter().enumerate() {
        b[k * m_in + a] = 1.0;
    }
    for (j, &k) in flex.iter().enumerate() {
        b[k * m_in + na + j] = 1.0;
    }
    // M0, C0, K0 are in `matrices`, not in these tables
    let held_by_matrices = || Table {
        slices: 0,
        len: 0,
        data: Vec::new(),
    };
    let data = LtvData {
        t: (0..nt).map(|i| tab.time(i)).collect(),
        n,
        m: m_in,
        p: 0,
        mass: held_by_matrices(),
        damping: held_by_matrices(),
        stiffness: held_by_matrices(),
        input: Table {
            slices: 1,
            len: n * m_in,
            data: b,
        },
        output: Table {
            slices: 1,
            len: 0,
            data: Vec::new(),
        },
        excitation: cfg.internal_excitation.then(|| Table {
            slices: nt,
            len: n,
            data: tab.sigma.data.clone(),
        }),
        nominal: None,
        q0: vec![0.0; n],
        qd0: vec![0.0; n],
    };
    let modal = modal_set(mech, &kp_dof);
    let matrices = VariantMatrices {
        tab: tab.clone(),
        terms,
        kp_dof,
    };
    Ok(AmiTables {
        matrices: Some(Arc::new(matrices)),
        ..AmiTables::new(Arc::new(data), modal)
    })
}

/// M0, C0, K0 of a stiffening variant on the grid of the linearisation
/// tables, formed on demand ([`GridMatrices`]): M = M0 (the record of the
/// tables), C = D0 + C0 (D0 + 0.0 without the velocity terms:
/// [`crate::perturbation::modes::variant_damping`]), K = Kεε + N0 (if
/// dynamic) + G0 (if geometric) + diag(Kp)
/// ([`crate::perturbation::modes::variant_stiffness`], the same sums in the
/// same order). n DOFs, one matrix per grid point of the tables (units of
/// the perturbation system: kg, kg m², N s/m, N/m, N m/rad…).
pub struct VariantMatrices {
    tab: Arc<Tables>,
    terms: Terms,
    /// Kp on the DOFs [N m/rad] (0 off the actuated joints).
    kp_dof: Vec<f64>,
}

impl GridMatrices for VariantMatrices {
    fn dofs(&self) -> usize {
        self.tab.n
    }

    fn points(&self) -> usize {
        self.tab.len()
    }

    fn mass(&self, k: usize) -> &[f64] {
        let n = self.tab.n;
        &self.tab.m.at(k.min(self.tab.len().max(1) - 1))[..n * n]
    }

    fn write(&self, which: Matrix, k: usize, out: &mut [f64]) {
        let tab = &*self.tab;
        let k = k.min(tab.len().max(1) - 1);
        let nn = tab.n * tab.n;
        let out = &mut out[..nn];
        match which {
            Matrix::Mass => out.copy_from_slice(self.mass(k)),
            Matrix::Damping => variant_damping(tab, k, self.terms, out),
            Matrix::Stiffness => variant_stiffness(tab, k, self.terms, &self.kp_dof, out),
        }
    }
}

impl AmiShared {
    /// Build the LTV data of `p`'s tables and configuration and analyse its
    /// modes (timed). Errors: [`ami_tables`], the modal analysis.
    pub fn build(p: &Perturbation, key: AmiKey) -> Result<AmiShared, String> {
        Self::build_on(&p.lin.mech, &p.tab, p.config(), key)
    }

    /// [`AmiShared::build`] from the mechanism, tables and configuration.
    pub fn build_on(
        mech: &Mechanism,
        tab: &Arc<Tables>,
        cfg: &Config,
        key: AmiKey,
    ) -> Result<AmiShared, String> {
        let start = Instant::now();
        let tables = Arc::new(ami_tables(mech, tab, cfg)?);
        let track = tables.analyse()?;
        Ok(AmiShared {
            key,
            tables,
            track,
            analysis_seconds: start.elapsed().as_secs_f64(),
            built: std::sync::Mutex::new(Vec::new()),
        })
    }

    /// The frequency table of the outputs `omega[r]`
    /// ([`ModeTable::build`] on the `nt` grid points of the tables and
    /// the DOFs `active`) from this analysis's eigenvalues, if its modal set
    /// is `active` (the same eigenproblem: K0 of the variant with Kp and
    /// M0, symmetric parts, on the same DOFs, by the same reduction and
    /// eigenvalue iteration, so the values are the same bit for bit); None
    /// otherwise. Allocates nt · r values.
    pub fn mode_table(&self, active: &[usize], nt: usize, r: usize) -> Option<ModeTable> {
        let tr = &self.track;
        let ns = tr.size();
        if tr.modal != active || tr.t.is_empty() {
            return None;
        }
        let r = r.min(ns);
        let mut omega2 = Vec::with_capacity(nt * r);
        let mut sorted = vec![0.0; ns];
        for k in 0..nt {
            // (a single analysed point if M0 and K0 are constant)
            let kk = k.min(tr.t.len() - 1);
            sorted.copy_from_slice(&tr.omega2[kk * ns..(kk + 1) * ns]);
            sorted.sort_by(f64::total_cmp);
            omega2.extend_from_slice(&sorted[..r]);
        }
        Some(ModeTable { r, omega2 })
    }

    /// The logSolver line of the modal analysis: time, modal set, crossings
    /// and low-MAC (veering) events.
    pub fn report(&self) -> String {
        let tr = &self.track;
        let ns = tr.size();
        let n = self.tables.data.n;
        let crossings = tr
            .events
            .iter()
            .filter(|e| e.kind == TrackEventKind::Crossing)
            .count();
        let low = tr.events.len() - crossings;
        let mut s = format!(
            "AMI modal analysis: {ns} modal DOFs of {n} ({}), {} grid points in {:.3} s; {crossings} mode crossing(s), {low} low-MAC (veering) match(es)",
            if ns == n {
                "all DOFs".to_string()
            } else {
                format!("flexible DOFs, {} joint DOFs physical", n - ns)
            },
            tr.t.len(),
            self.analysis_seconds
        );
        for e in tr.events.iter().take(10) {
            s.push_str(&format!(
                "; {:?} of modes {} and {} at t = {:.4} s (MAC {:.3})",
                e.kind,
                e.modes.0 + 1,
                e.modes.1 + 1,
                e.time,
                e.mac
            ));
        }
        if tr.events.len() > 10 {
            s.push_str(&format!("; … {} more", tr.events.len() - 10));
        }
        s
    }
}

/// One AMI simulation: the perturbation (tables, outputs) and the modal
/// integrator. Workspaces allocated in [`AmiCore::new`].
pub struct AmiCore {
    pub pert: Perturbation,
    pub shared: Arc<AmiShared>,
    pub integ: AmiIntegrator,
    u: Vec<f64>,
    dq: Vec<f64>,
    /// The parameter `modes` (without the static-correction vectors).
    modes: usize,
    /// MDM with the joints physical: the plain joints-locked basis, without
    /// the static correction of the joint coupling (named in a divergence).
    plain_joint_basis: bool,
    /// The output rows from the modal state, its state x and the rows y.
    map: Arc<OutputMap>,
    x: Vec<f64>,
    rows: Vec<f64>,
    /// [`OutputMap::block_ratios`] of the perturbation's validity bounds.
    ratios: [f64; 5],
}

impl AmiCore {
    /// Errors: `modes` outside 1..=|S| (naming the modal set), a singular
    /// modal mass, a singular K0 on the modal DOFs with MAM.
    pub fn new(
        pert: Perturbation,
        shared: Arc<AmiShared>,
        modes: usize,
        correction: Correction,
        frozen: bool,
    ) -> Result<AmiCore, String> {
        let ns = shared.tables.modal.len();
        if modes == 0 || modes > ns {
            return Err(format!(
                "parameter modes = {modes} must be between 1 and {ns}, the number of modal DOFs ({})",
                if ns == pert.tab.n {
                    "all DOFs: prescribed joints or Kp > 0 on every joint"
                } else {
                    "the flexible DOFs: the joints without Kp stay physical"
                }
            ));
        }
        let params = GenAlphaParams::from_rho_inf(pert.config().rho_inf)?;
        let config = AmiConfig {
            modes,
            correction,
            frozen,
            params,
        };
        let choice = (modes, correction, frozen);
        let cached = shared.built.lock().ok().and_then(|b| {
            b.iter()
                .find(|e| e.0 == choice)
                .map(|e| (e.1, e.2.clone(), e.3.clone(), e.4.clone()))
        });
        let (integ, map) = match cached {
            Some((built, model, mam, map)) => {
                // the parts do not depend on ρ∞ (not in the key)
                let config = AmiConfig {
                    params: config.params,
                    ..built
                };
                (
                    AmiIntegrator::from_parts(shared.tables.clone(), model, mam, config),
                    map,
                )
            }
            None => {
                // MAM (and, joints physical, the excitation correction): the
                // basis carries the static correction vectors of
                // [`StaticShapes::select`] (module doc of `crate::ami`)
                let joints_physical = shared.tables.modal.len() < pert.tab.n;
                let na = pert.lin.mech.n_actuators();
                let (integ, config) =
                    match StaticShapes::select(correction, joints_physical, na > 0) {
                        Some((shapes, output)) => {
                            let (track, extra) =
                                augment_static(&shared.tables, &shared.track, modes, shapes, na)?;
                            let config = AmiConfig {
                                modes: modes + extra,
                                correction: output,
                                ..config
                            };
                            (
                                AmiIntegrator::with_track(shared.tables.clone(), track, config)?,
                                config,
                            )
                        }
                        None => (
                            AmiIntegrator::new(shared.tables.clone(), &shared.track, config)?,
                            config,
                        ),
                    };
                let (model, mam) = integ.parts();
                let map = Arc::new(OutputMap::build(
                    &pert,
                    &model,
                    mam.as_deref(),
                    shared.tables.data.m,
                    shared.tables.data.t.len(),
                )?);
                if let Ok(mut b) = shared.built.lock() {
                    b.push((choice, config, model, mam, map.clone()));
                }
                (integ, map)
            }
        };
        let n = pert.tab.n;
        let m = shared.tables.data.m;
        let plain_joint_basis =
            correction == Correction::Displacement && shared.tables.modal.len() < n;
        let ratios = map.block_ratios(pert.bounds());
        let mut core = AmiCore {
            pert,
            shared,
            modes,
            plain_joint_basis,
            integ,
            u: vec![0.0; m],
            dq: vec![0.0; n],
            x: vec![0.0; map.nx],
            rows: vec![0.0; map.rows],
            ratios,
            map,
        };
        let t0 = core.pert.tab.t0;
        core.reset(t0)?;
        Ok(core)
    }

    /// Hold inputs δu_d, σ_in (as [`Perturbation::set_inputs`]).
    /// The perturbation only forms the outputs (its δu_d,
    /// [`Perturbation::hold_du`]); its system input is set at
    /// [`AmiCore::reset`].
    pub fn set_inputs(&mut self, du: &[f64], sigma: &[f64]) {
        self.pert.hold_du(du);
        let na = du.len();
        self.u[..na].copy_from_slice(du);
        self.u[na..].copy_from_slice(sigma);
    }

    /// Start at t0 with the held inputs: at rest from δq = 0, or, where the
    /// static start applies ([`crate::perturbation::statics`]), from the static
    /// equilibrium of the reduced model (the actuated joints held for
    /// `start = "static"`)
    /// ([`AmiIntegrator::initialize_static`]; δq its reconstruction).
    pub fn reset(&mut self, t0: f64) -> Result<(), String> {
        let p = &self.pert;
        if crate::perturbation::statics::applies(p.lin.start, &p.lin.mech, &p.lin.nominal, t0) {
            let hold =
                crate::perturbation::statics::held_joints(p.lin.start, &p.lin.nominal, p.tab.n);
            self.integ.initialize_static(t0, &self.u, &hold)?;
        } else {
            self.integ.initialize(t0, &self.u)?;
        }
        let na = self.pert.du_len();
        self.pert.set_inputs(&self.u[..na], &self.u[na..]);
        self.pert.reset(t0).map_err(|e| e.0)?;
        self.sync()
    }

    /// Integrate t → t + h [s] in sub-steps of at most `max_step` [s]
    /// ([`crate::plant::substep_plan`], its errors; then
    /// [`AmiCore::step_planned`]).
    pub fn step(&mut self, t: f64, h: f64, max_step: f64) -> Result<(), StepError> {
        let plan = crate::plant::substep_plan(t, h, max_step)?;
        self.step_planned(t, h, plan)
    }

    /// Integrate t → t + h [s] in the sub-steps `plan` = (n_sub, h_sub [s])
    /// of [`crate::plant::substep_plan`] (no allocation; module doc,
    /// "Stepping").
    /// Error [`StepError::Input`] if t + h lies beyond the tables (the AMI
    /// needs them up front: to the experiment's stop time, or to the end of
    /// the nominal motion if it comes to rest, when the tables hold).
    pub fn step_planned(&mut self, t: f64, h: f64, plan: (usize, f64)) -> Result<(), StepError> {
        let last = self.pert.tab.t_last();
        if !self.pert.tab.covers(t + h) {
            return Err(StepError::Input(format!(
                "fidelity ami: t + h = {} s lies beyond the modal tables, built up front for [{}, {last}] s (the experiment's stopTime given to fmi2SetupExperiment, else the default experiment's; the nominal motion does not come to rest)",
                t + h,
                self.pert.tab.t0
            )));
        }
        let u = std::mem::take(&mut self.u);
        let r = self.integ.step_planned(t, h, plan, &u);
        self.u = u;
        r?;
        self.sync_rows();
        // a diverging modal solution (e.g. an unstable sampled loop around a
        // truncated model) is stopped where the first-order perturbation
        // loses its meaning, like the perturbation fidelity's (checked at
        // the communication points; the state goes back to t); δq itself
        // only when the bound ρ‖x‖ of the output map does not exclude it
        if self.map.within(
            &self.x,
            self.pert.bounds(),
            self.pert.bound_scale(),
            &self.ratios,
        ) {
            return Ok(());
        }
        self.sync().map_err(|message| StepError::Diverged {
            time: t + h,
            message,
        })?;
        if let Some(why) = self.pert.bound_violation() {
            let message = self.pert.divergence_message(t + h, &why);
            self.integ.undo_step();
            self.sync()
                .map_err(|message| StepError::Diverged { time: t, message })?;
            let why_basis = if self.plain_joint_basis {
                "; modeCorrection = displacement integrates the plain joints-locked modal basis, \
                 which lacks the static correction of the joint coupling: its truncated \
                 joints-free modes can lie near the sampling rate and destabilise a sampled \
                 closed loop that the full model keeps stable (modeCorrection = acceleration \
                 adds the correction)"
            } else {
                ""
            };
            return Err(StepError::Diverged {
                time: t,
                message: format!("fidelity ami, modes = {}: {message}{why_basis}", self.modes),
            });
        }
        Ok(())
    }

    /// Continue from a saved modal state ([`AmiIntegrator::save_state`])
    /// integrated with the held inputs ([`AmiCore::set_inputs`] first).
    pub fn restore(&mut self, saved: &[f64]) -> Result<(), String> {
        self.integ.restore_state(saved)?;
        self.integ.hold(&self.u)?;
        self.sync()
    }

    /// The output rows at the integrator's time from the modal state (the
    /// perturbation state's time set to it, its δq left as it was).
    fn sync_rows(&mut self) {
        let s = self.integ.state();
        let r = s.q.len();
        let m = self.u.len();
        self.x[..r].copy_from_slice(&s.q);
        self.x[r..2 * r].copy_from_slice(&s.qd);
        self.x[2 * r..3 * r].copy_from_slice(&s.qdd);
        self.x[3 * r..3 * r + m].copy_from_slice(&self.u);
        self.x[3 * r + m] = 1.0;
        self.pert.state.t = s.t;
        let at = self.shared.tables.data.locate(s.t);
        self.map.apply(at, &self.x, &mut self.rows);
    }

    /// δq (by the correction), δq̇, δq̈ (MDM) into the perturbation state,
    /// and the output rows.
    fn sync(&mut self) -> Result<(), String> {
        self.sync_rows();
        self.integ.delta_q(&mut self.dq)?;
        let s = &mut self.pert.state;
        s.t = self.integ.time();
        s.q.copy_from_slice(&self.dq);
        let (qd, qdd) = self.integ.mdm_rates();
        s.qd.copy_from_slice(qd);
        s.qdd.copy_from_slice(qdd);
        Ok(())
    }

    /// The outputs at the integrator's time from the output rows.
    pub fn sample(&self, out: &mut Outputs) {
        self.pert.sample_rows(&self.rows, out);
    }

    /// The outputs by the full reconstruction of δq, δq̇, δq̈ (the reference
    /// of [`AmiCore::sample`]). Error: a singular K0,SS (MAM).
    pub fn sample_full(&mut self, out: &mut Outputs) -> Result<(), String> {
        self.sync()?;
        self.pert.sample(out);
        Ok(())
    }
}

/// The loads whose static responses ψ = K_S,SS⁻¹ L augment the n modes
/// (modal truncation augmentation, [`ModalTrack::augmented`]), one variant
/// per placement of the joints.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StaticShapes {
    /// Joints physical (no Kp): L = M0,SP, the inertia load of unit
    /// accelerations of the physical (joint) DOFs P on S (one per joint
    /// DOF): the static correction of the joint coupling.
    JointCoupling,
    /// Kp inside the plant (every DOF modal): L = B_S of the actuator inputs
    /// δu_d, unit joint torques (one per actuator), K_S incl. Kp: the
    /// truncated modes' quasi-static response to δu, integrated as reduced
    /// coordinates instead of MAM's direct feed-through δu → δe, followed
    /// by two blocks of load-dependent Ritz vectors (K_S⁻¹ M0)^j K_S⁻¹ B_S,
    /// j = 1, 2 ([`StaticShapes::depth`]), so that the truncated joint
    /// compliance is not concentrated in one Ritz mode per actuator.
    Actuators,
}

impl StaticShapes {
    /// The number of blocks of the Krylov sequence K_S⁻¹ L, (K_S⁻¹ M0) K_S⁻¹ L, …
    /// ([`ModalTrack::augmented`]): 1 for the joint coupling, 3 for the
    /// actuators.
    pub fn depth(self) -> usize {
        match self {
            StaticShapes::JointCoupling => 1,
            StaticShapes::Actuators => 3,
        }
    }

    /// The augmentation of `correction` and the output correction the
    /// integrator then applies, or None for the plain modal basis
    /// (`joints_physical`: the modal set is the flexible DOFs; `actuated`:
    /// the mechanism has actuated joints). Joints physical: MAM and the
    /// excitation correction on [`StaticShapes::JointCoupling`], each with
    /// its own output. Kp inside the plant (every DOF modal, actuated
    /// joints): MAM on [`StaticShapes::Actuators`] with the excitation-type
    /// output (the static correction of σεm0 only; δu reaches δq through
    /// the augmented basis, no feed-through); the excitation correction and
    /// MDM on the plain modes. No joint DOFs (prescribed joints): the plain
    /// modes, every correction as configured.
    pub fn select(
        correction: Correction,
        joints_physical: bool,
        actuated: bool,
    ) -> Option<(StaticShapes, Correction)> {
        match (correction, joints_physical, actuated) {
            (Correction::Displacement, _, _) => None,
            (c, true, _) => Some((StaticShapes::JointCoupling, c)),
            (Correction::Acceleration, false, true) => {
                Some((StaticShapes::Actuators, Correction::Excitation))
            }
            _ => None,
        }
    }
}

/// The track of the first `modes` modes augmented by the static responses of
/// the modal DOFs S to the loads `shapes` ([`StaticShapes`]; `actuators`: the
/// number of actuator inputs δu_d, the first columns of B), ψ = K_S,SS⁻¹ L
/// orthonormalised ([`ModalTrack::augmented`]). Returns the track and the
/// number of vectors added (≤ depth × the number of load shapes, ≤ |S| − modes).
/// Error: a singular K0,SS.
pub fn augment_static(
    tables: &AmiTables,
    track: &ModalTrack,
    modes: usize,
    shapes: StaticShapes,
    actuators: usize,
) -> Result<(ModalTrack, usize), String> {
    let d = &*tables.data;
    let (n, m_in) = (d.n, d.m);
    let modal = &tables.modal;
    let phys = tables.physical();
    // the load matrix (n×·, row-major, `stride` columns) and its columns
    let (cols, stride): (Vec<usize>, usize) = match shapes {
        StaticShapes::JointCoupling => (phys, n),
        StaticShapes::Actuators => ((0..actuators.min(m_in)).collect(), m_in),
    };
    let nl = cols.len();
    let load = |k: usize, l: &mut [f64]| {
        let src = match shapes {
            StaticShapes::JointCoupling => tables.mass_at(k),
            StaticShapes::Actuators => d.input.slice(k),
        };
        for (i, &a) in modal.iter().enumerate() {
            for (j, &c) in cols.iter().enumerate() {
                l[i * nl + j] = src[a * stride + c];
            }
        }
    };
    track.augmented(tables, modes, nl, shapes.depth(), &load)
}

/// [`augment_static`] with [`StaticShapes::JointCoupling`]: the static
/// response of S to unit accelerations of the physical (joint) DOFs P.
pub fn augment_joint_coupling(
    tables: &AmiTables,
    track: &ModalTrack,
    modes: usize,
) -> Result<(ModalTrack, usize), String> {
    augment_static(tables, track, modes, StaticShapes::JointCoupling, 0)
}

/// The core of the `ami` fidelity for `key` with the perturbation `pert`,
/// its modal analysis taken from `ami_cache` (or built and cached there),
/// and the log line of the modal analysis.
pub(super) fn core(
    ami_cache: &AmiCache,
    pert: Perturbation,
    key: &Key,
) -> Result<(Core, Option<String>), String> {
    let (shared, log) = shared(ami_cache, &pert.lin.mech, &pert.tab, &key.config, key.grid)?;
    core_with(shared, log, pert, key)
}

/// The modal analysis of the tables `tab` with the configuration `cfg` on
/// the grid `grid` [s]: from the model's cache, or built and cached. Returns
/// it with its logSolver line. Errors: [`ami_tables`], the modal analysis, a
/// poisoned cache.
pub(super) fn shared(
    ami_cache: &AmiCache,
    mech: &Mechanism,
    tab: &Arc<Tables>,
    cfg: &Config,
    grid: f64,
) -> Result<(Arc<AmiShared>, String), String> {
    let ak = AmiKey {
        stiffening: cfg.stiffening,
        kp: cfg.kp.clone(),
        internal_excitation: cfg.internal_excitation,
        grid,
        t0: tab.t0,
        t_last: tab.t_last(),
    };
    let mut cache = ami_cache
        .lock()
        .map_err(|_| "the AMI cache is poisoned".to_string())?;
    Ok(match cache.iter().find(|s| s.key == ak) {
        Some(s) => (
            s.clone(),
            format!(
                "AMI modal analysis reused (shared by the instances of this model): {}",
                s.report()
            ),
        ),
        None => {
            let s = Arc::new(AmiShared::build_on(mech, tab, cfg, ak)?);
            let log = s.report();
            cache.push(s.clone());
            (s, log)
        }
    })
}

/// The AMI core on `pert` with the modal analysis `shared` (its logSolver
/// line `log`) and the modes, correction and basis of `key`.
pub(super) fn core_with(
    shared: Arc<AmiShared>,
    log: String,
    pert: Perturbation,
    key: &Key,
) -> Result<(Core, Option<String>), String> {
    let a = &key.ami;
    let core = Core::Ami(Box::new(AmiCore::new(
        pert,
        shared,
        a.modes,
        a.correction,
        a.frozen,
    )?));
    Ok((core, Some(log)))
}

impl AmiShared {
    /// The integrators' immutable parts built on these tables so far, each
    /// with a label "n = 4, excitation" (frozen: ", frozen"), for
    /// [`super::memory`].
    pub(super) fn built_parts(&self) -> Vec<BuiltParts> {
        let Ok(built) = self.built.lock() else {
            return Vec::new();
        };
        built
            .iter()
            .map(|((modes, corr, frozen), _, model, mam, map)| {
                let label = format!(
                    "n = {modes}, {}{}",
                    match corr {
                        Correction::Displacement => "displacement",
                        Correction::Acceleration => "acceleration",
                        Correction::Excitation => "excitation",
                    },
                    if *frozen { ", frozen" } else { "" }
                );
                (label, model.clone(), mam.clone(), map.clone())
            })
            .collect()
    }
}

/// A label and the parts of one built integrator ([`AmiShared::built_parts`]).
pub(super) type BuiltParts = (
    String,
    Arc<crate::ami::ReducedModel>,
    Option<Arc<crate::ami::mam::MamOperator>>,
    Arc<OutputMap>,
);

impl OutputMap {
    /// Allocated bytes of the map [B].
    pub fn bytes(&self) -> usize {
        8 * (self.coef.capacity() + self.rho.capacity()) + 8 * self.cols.capacity()
    }
}

#[cfg(test)]
mod tests {
    use super::OutputMap;

    /// An output map with only ρ set (n DOFs, the blocks z, ż, z̈, u, 1).
    fn map(rho: Vec<f64>, blocks: [usize; 6]) -> OutputMap {
        OutputMap {
            rows: 0,
            nx: blocks[5],
            cols: Vec::new(),
            coef: Vec::new(),
            blocks,
            rho,
        }
    }

    #[test]
    fn the_first_test_of_within_accepts_no_state_that_the_test_per_dof_refuses() {
        // a small linear congruential generator: states from far inside to
        // far beyond the bounds, ρ with zeros, one infinite bound
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let blocks = [0, 3, 6, 9, 11, 12];
        let n = 7;
        let (mut accepted_first, mut refused) = (0, 0);
        for case in 0..2000 {
            let rho: Vec<f64> = (0..5 * n)
                .map(|_| if next() < 0.2 { 0.0 } else { next() })
                .collect();
            let mut bounds: Vec<f64> = (0..n).map(|_| 0.1 + next()).collect();
            if case % 7 == 0 {
                bounds[case % n] = f64::INFINITY;
            }
            let m = map(rho, blocks);
            let ratios = m.block_ratios(&bounds);
            let size = 10f64.powf(-3.0 + 4.0 * next());
            let mut x: Vec<f64> = (0..12).map(|_| size * (2.0 * next() - 1.0)).collect();
            x[11] = 1.0 * size;
            let scale = 0.5 + next();
            let per_dof = m.within(&x, &bounds, scale, &[f64::INFINITY; 5]);
            let with_first = m.within(&x, &bounds, scale, &ratios);
            assert_eq!(with_first, per_dof, "case {case}");
            let s: f64 = ratios
                .iter()
                .enumerate()
                .map(|(b, r)| {
                    let xb = &x[blocks[b]..blocks[b + 1]];
                    r * xb.iter().map(|v| v * v).sum::<f64>().sqrt()
                })
                .sum();
            accepted_first += usize::from(s <= (1.0 - 2e-9) * scale);
            refused += usize::from(!per_dof);
        }
        // both branches taken
        assert!(
            accepted_first > 100 && refused > 100,
            "{accepted_first} {refused}"
        );
        // a non-finite state is refused
        let m = map(vec![1.0; 5], [0, 1, 2, 3, 4, 5]);
        let bounds = [1.0];
        let ratios = m.block_ratios(&bounds);
        assert!(!m.within(&[f64::NAN, 0.0, 0.0, 0.0, 0.0], &bounds, 1.0, &ratios));
        assert!(m.within(&[0.1, 0.0, 0.0, 0.0, 0.0], &bounds, 1.0, &ratios));
    }
}
