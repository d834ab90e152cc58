//! Shared helpers of the AMI tests: synthetic LTV tables and runs of the
//! full and the modal integration on the same time grid.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::sync::Arc;

use flexplant::ami::{AmiConfig, AmiIntegrator, AmiTables, Correction, FullLtv, ModalTrack};
use flexplant::integrator::{GenAlpha, GenAlphaParams, GenAlphaState};
use flexplant::ltv::data::LtvData;
use flexplant::npz::NpyArray;

/// Deterministic xorshift64* generator in [-1, 1).
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// Row-major product a (n×k) · b (k×m).
pub fn matmul(a: &[f64], b: &[f64], n: usize, k: usize, m: usize) -> Vec<f64> {
    let mut c = vec![0.0; n * m];
    for i in 0..n {
        for l in 0..k {
            let x = a[i * k + l];
            for j in 0..m {
                c[i * m + j] += x * b[l * m + j];
            }
        }
    }
    c
}

pub fn transpose(a: &[f64], n: usize, m: usize) -> Vec<f64> {
    let mut t = vec![0.0; n * m];
    for i in 0..n {
        for j in 0..m {
            t[j * n + i] = a[i * m + j];
        }
    }
    t
}

/// A random SPD matrix A Aᵀ + shift I of size n.
pub fn random_spd(rng: &mut Rng, n: usize, shift: f64) -> Vec<f64> {
    let a: Vec<f64> = (0..n * n).map(|_| rng.next()).collect();
    let mut s = matmul(&a, &transpose(&a, n, n), n, n, n);
    for i in 0..n {
        s[i * n + i] += shift;
    }
    s
}

/// Tables on grid `t`: `mck(k)` gives (M, C, K) at t[k] (row-major n×n);
/// B is n×1 (`b`), no s, Cy = I.
pub fn tables(
    t: &[f64],
    n: usize,
    mck: impl Fn(f64) -> (Vec<f64>, Vec<f64>, Vec<f64>),
    b: &[f64],
) -> LtvData {
    let nt = t.len();
    let (mut m, mut c, mut k) = (Vec::new(), Vec::new(), Vec::new());
    for &tk in t {
        let (a, bb, cc) = mck(tk);
        m.extend(a);
        c.extend(bb);
        k.extend(cc);
    }
    let mut arrays = BTreeMap::new();
    arrays.insert("t".to_string(), NpyArray::new(vec![nt], t.to_vec()));
    arrays.insert("M".to_string(), NpyArray::new(vec![nt, n, n], m));
    arrays.insert("C".to_string(), NpyArray::new(vec![nt, n, n], c));
    arrays.insert("K".to_string(), NpyArray::new(vec![nt, n, n], k));
    arrays.insert("B".to_string(), NpyArray::new(vec![n, 1], b.to_vec()));
    let mut eye = vec![0.0; n * n];
    for i in 0..n {
        eye[i * n + i] = 1.0;
    }
    arrays.insert("Cy".to_string(), NpyArray::new(vec![n, n], eye));
    LtvData::from_arrays("synthetic", arrays).expect("valid synthetic tables")
}

/// Constant (time-invariant) tables: a single grid point.
pub fn constant_tables(n: usize, m: Vec<f64>, c: Vec<f64>, k: Vec<f64>, b: &[f64]) -> LtvData {
    tables(&[0.0], n, move |_| (m.clone(), c.clone(), k.clone()), b)
}

/// A uniform grid of `nt` points on [0, t_end].
pub fn grid(t_end: f64, nt: usize) -> Vec<f64> {
    (0..nt)
        .map(|k| t_end * k as f64 / (nt - 1) as f64)
        .collect()
}

/// A run: communication step `h` [s], `steps` of them, sub-step `max_step`
/// [s], input u held.
#[derive(Clone, Copy, Debug)]
pub struct Run {
    pub h: f64,
    pub steps: usize,
    pub max_step: f64,
    pub u: f64,
}

/// δq at every communication point t = j·h, j = 1..=steps, of the full LTV.
pub fn run_full(tables: &AmiTables, params: GenAlphaParams, run: Run) -> Vec<Vec<f64>> {
    let Run {
        h,
        steps,
        max_step,
        u,
    } = run;
    let n = tables.data.n;
    let uu = [u];
    let sys = FullLtv { tables, u: &uu };
    let mut st = GenAlphaState::zeros(n);
    st.q.copy_from_slice(&tables.data.q0);
    st.qd.copy_from_slice(&tables.data.qd0);
    let mut ga = GenAlpha::new(n, params);
    ga.initialize(&sys, &mut st).unwrap();
    let n_sub = (h / max_step).round().max(1.0) as usize;
    let hs = h / n_sub as f64;
    let mut out = Vec::new();
    for j in 0..steps {
        let t0 = j as f64 * h;
        for s in 1..=n_sub {
            let tn = if s == n_sub {
                t0 + h
            } else {
                t0 + hs * s as f64
            };
            ga.step_h(&sys, &mut st, hs, tn).unwrap();
        }
        out.push(st.q.clone());
    }
    out
}

/// The same for AMI; `static_form` selects the standard static-correction
/// output instead of the configured correction.
pub fn run_ami(
    tables: &Arc<AmiTables>,
    track: &ModalTrack,
    config: AmiConfig,
    run: Run,
    static_form: bool,
) -> Vec<Vec<f64>> {
    let Run {
        h,
        steps,
        max_step,
        u,
    } = run;
    let n = tables.data.n;
    let mut ami = AmiIntegrator::new(tables.clone(), track, config).unwrap();
    ami.initialize(0.0, &[u]).unwrap();
    let mut out = Vec::new();
    let mut dq = vec![0.0; n];
    for j in 0..steps {
        ami.step(j as f64 * h, h, max_step, &[u]).unwrap();
        if static_form {
            ami.delta_q_static_correction(&mut dq).unwrap();
        } else {
            ami.delta_q(&mut dq).unwrap();
        }
        out.push(dq.clone());
    }
    out
}

pub fn config(modes: usize, correction: Correction, frozen: bool) -> AmiConfig {
    AmiConfig {
        modes,
        correction,
        frozen,
        params: GenAlphaParams::trapezoidal(),
    }
}

/// max_t ‖a − b‖∞ / max_t ‖b‖∞.
pub fn rel_error(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let num = a
        .iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f64::max);
    let den = b.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    num / den
}

/// [`rel_error`] restricted to the DOFs `dofs`.
pub fn rel_error_on(a: &[Vec<f64>], b: &[Vec<f64>], dofs: &[usize]) -> f64 {
    let pick = |v: &[Vec<f64>]| -> Vec<Vec<f64>> {
        v.iter()
            .map(|x| dofs.iter().map(|&i| x[i]).collect())
            .collect()
    };
    rel_error(&pick(a), &pick(b))
}

/// The M-orthonormal modes of (k, m), columns ascending in ω², by nalgebra's
/// Cholesky reduction and symmetric QR (what the crate's `symmetric_modes`
/// did before its own solver), so that the random test systems do not
/// depend on the solver under test: the signs of these shapes enter K(t).
pub fn reference_modes(k: &[f64], m: &[f64], n: usize) -> Vec<f64> {
    use nalgebra::{Cholesky, DMatrix, SymmetricEigen};
    let ks = DMatrix::from_fn(n, n, |i, j| 0.5 * (k[i * n + j] + k[j * n + i]));
    let ms = DMatrix::from_fn(n, n, |i, j| 0.5 * (m[i * n + j] + m[j * n + i]));
    let l = Cholesky::new(ms).expect("M positive definite").l();
    let a1 = l.solve_lower_triangular(&ks).expect("L regular");
    let a = l
        .solve_lower_triangular(&a1.transpose())
        .expect("L regular");
    let eig = SymmetricEigen::new(0.5 * (&a + a.transpose()));
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&x, &y| eig.eigenvalues[x].total_cmp(&eig.eigenvalues[y]));
    let y = DMatrix::from_fn(n, n, |i, j| eig.eigenvectors[(i, order[j])]);
    let phi = l.transpose().solve_upper_triangular(&y).expect("L regular");
    (0..n * n).map(|e| phi[(e / n, e % n)]).collect()
}

/// A random `n`-DOF LTV on a uniform grid of `nt` points over [0, t_end]:
/// M = I + A Aᵀ/(4N) (random A); K(t) = M Ψ (Λ + s(t) B) Ψᵀ M with Ψ the
/// M-orthonormal modes of a random SPD matrix, Λ = diag((2 + 3i)²) [rad²/s²]
/// and B symmetric random with |B_ij| ≤ 0.03 ω_i ω_j, s(t) = sin²(πt/t_end);
/// C = 0.05 M + 0.001 K. With `joints` the DOFs 0 and 1 get zero stiffness
/// (free joints, singular K) and stay physical. Load
/// r(t) = p (1 − cos t) with a random p, plus u = 1 on DOF 0.
pub fn random_system(n: usize, t_end: f64, nt: usize, joints: bool) -> Arc<AmiTables> {
    let mut rng = Rng(0x0030_d0f5);
    let mut m = random_spd(&mut rng, n, 0.0);
    for v in m.iter_mut() {
        *v /= 4.0 * n as f64;
    }
    for i in 0..n {
        m[i * n + i] += 1.0;
    }
    let kref = random_spd(&mut rng, n, 1.0);
    let psi = reference_modes(&kref, &m, n);
    let omega: Vec<f64> = (0..n).map(|i| 2.0 + 3.0 * i as f64).collect();
    let mut b = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let v = 0.03 * rng.next() * omega[i] * omega[j];
            b[i * n + j] = v;
            b[j * n + i] = v;
        }
    }
    let p: Vec<f64> = (0..n).map(|_| 20.0 * rng.next()).collect();
    let mp = matmul(&m, &psi, n, n, n);
    let mpt = transpose(&mp, n, n);
    let mm = m.clone();
    let data = tables(
        &grid(t_end, nt),
        n,
        move |tk| {
            let s = (PI * tk / t_end).sin().powi(2);
            let mut lam = b.clone();
            for v in lam.iter_mut() {
                *v *= s;
            }
            for i in 0..n {
                lam[i * n + i] += omega[i] * omega[i];
            }
            let mut k = matmul(&matmul(&mp, &lam, n, n, n), &mpt, n, n, n);
            if joints {
                for i in 0..n {
                    for j in 0..2 {
                        k[i * n + j] = 0.0;
                        k[j * n + i] = 0.0;
                    }
                }
            }
            let c: Vec<f64> = mm
                .iter()
                .zip(&k)
                .map(|(a, b)| 0.05 * a + 0.001 * b)
                .collect();
            (mm.clone(), c, k)
        },
        &{
            let mut e0 = vec![0.0; n];
            e0[0] = 1.0;
            e0
        },
    );
    let mut tab = AmiTables::all_modal(Arc::new(data));
    if joints {
        tab.modal = (2..n).collect();
    }
    tab.load = Some(Arc::new(move |t: f64, r: &mut [f64]| {
        let f = 1.0 - t.cos();
        for (ri, pi) in r.iter_mut().zip(&p) {
            *ri = pi * f;
        }
    }));
    Arc::new(tab)
}
