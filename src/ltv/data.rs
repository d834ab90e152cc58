//! The tabulated data of an LTV plant: load from `.npz`, check, interpolate.
//!
//! Arrays (n DOFs, m inputs, p outputs, nt time points):
//!
//! | array | shape | meaning |
//! |---|---|---|
//! | `t` | (nt,) | time grid [s], strictly increasing, nt ≥ 1 |
//! | `M`, `C`, `K` | (nt, n, n) or (n, n) | mass, damping, stiffness |
//! | `B` | (nt, n, m) or (n, m) | input matrix |
//! | `Cy` | (nt, p, n) or (p, n) | output matrix |
//! | `s` (optional) | (nt, n) or (n,) | known excitation |
//! | `y0` (optional) | (nt, p) or (p,) | nominal output |
//! | `q0`, `qd0` (optional) | (n,) | initial δq, δq̇ (default 0) |
//!
//! A 2-D matrix (1-D vector) is constant in time. Tabulated arrays are
//! interpolated linearly in t between grid points and clamped (held at the
//! first/last value) outside `[t[0], t[nt−1]]`. All values must be finite and
//! every M(t_k) non-singular.

use std::collections::BTreeMap;
use std::path::Path;

use crate::engine::dense::{Lu, PivotTol};
use crate::npz::{shape_string, NpyArray};

/// Where a time falls on the grid: interpolate slice `i` and `i + 1` with
/// weight `w` ∈ [0, 1) on slice `i + 1` (w = 0 means exactly slice i).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridPoint {
    pub i: usize,
    pub w: f64,
}

/// A tabulated (or constant) array of `len` values per time point.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// 1 (constant) or nt slices.
    pub slices: usize,
    /// Values per slice.
    pub len: usize,
    /// `slices * len` values, slice-major (C order).
    pub data: Vec<f64>,
}

impl Table {
    /// Slice `k` (clamped to the last one for a constant table).
    pub fn slice(&self, k: usize) -> &[f64] {
        let k = k.min(self.slices - 1);
        &self.data[k * self.len..(k + 1) * self.len]
    }

    /// True if the table does not depend on time.
    pub fn is_constant(&self) -> bool {
        self.slices == 1
    }

    /// Value `j` of the interpolated slice at `at`.
    #[inline]
    pub fn value(&self, at: GridPoint, j: usize) -> f64 {
        if self.slices == 1 || at.w == 0.0 {
            self.slice(at.i)[j]
        } else {
            let a = self.data[at.i * self.len + j];
            let b = self.data[(at.i + 1) * self.len + j];
            a + at.w * (b - a)
        }
    }

    /// Write the interpolated slice at `at` into `out` (length `len`).
    pub fn interpolate_into(&self, at: GridPoint, out: &mut [f64]) {
        if self.slices == 1 || at.w == 0.0 {
            out.copy_from_slice(self.slice(at.i));
        } else {
            lerp_slices(out, self.slice(at.i), self.slice(at.i + 1), at.w);
        }
    }
}

/// out = a + w·(b − a) entry by entry (the linear interpolation of every
/// table of the crate; a, b at least as long as `out`).
#[inline]
pub fn lerp_slices(out: &mut [f64], a: &[f64], b: &[f64], w: f64) {
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o = x + w * (y - x);
    }
}

/// The checked data of an LTV plant.
#[derive(Clone, Debug, PartialEq)]
pub struct LtvData {
    /// t [s], strictly increasing.
    pub t: Vec<f64>,
    /// DOFs n, inputs m, outputs p.
    pub n: usize,
    pub m: usize,
    pub p: usize,
    /// M (n×n per slice)
    pub mass: Table,
    /// C (n×n)
    pub damping: Table,
    /// K (n×n)
    pub stiffness: Table,
    /// B (n×m)
    pub input: Table,
    /// Cy (p×n)
    pub output: Table,
    /// s (n), zero if absent
    pub excitation: Option<Table>,
    /// y0 (p), zero if absent
    pub nominal: Option<Table>,
    /// δq(t0), δq̇(t0)
    pub q0: Vec<f64>,
    pub qd0: Vec<f64>,
}

impl LtvData {
    /// Read and check the `.npz` at `path` (see the module table). Errors are
    /// messages beginning with the file name, naming the array and the
    /// expected shape.
    pub fn load(path: &Path) -> Result<LtvData, String> {
        let arrays = crate::npz::read_npz(path).map_err(|e| e.to_string())?;
        let file = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string());
        LtvData::from_arrays(&file, arrays)
    }

    /// [`LtvData::load`] with the arrays renamed by `map` (role → array
    /// name in the file; roles not in it keep their name); with a map the
    /// file's other arrays are ignored.
    pub fn load_mapped(
        path: &Path,
        map: Option<&BTreeMap<String, String>>,
    ) -> Result<LtvData, String> {
        let Some(map) = map else {
            return LtvData::load(path);
        };
        let file = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string());
        if let Some(role) = map.keys().find(|k| !KNOWN.contains(&k.as_str())) {
            return Err(format!(
                "{file}: unknown role `{role}` in plant.arrays (known: {})",
                KNOWN.join(", ")
            ));
        }
        let mut all = crate::npz::read_npz(path).map_err(|e| e.to_string())?;
        let mut arrays = BTreeMap::new();
        for role in KNOWN {
            let name = map.get(role).map_or(role, String::as_str);
            if let Some(a) = all.remove(name) {
                arrays.insert(role.to_string(), a);
            } else if map.contains_key(role) {
                return Err(format!(
                    "{file}: missing array `{name}` (named for `{role}` in plant.arrays)"
                ));
            }
        }
        LtvData::from_arrays(&file, arrays)
    }

    /// Check `arrays` read from `file` (used in messages).
    pub fn from_arrays(
        file: &str,
        mut arrays: BTreeMap<String, NpyArray>,
    ) -> Result<LtvData, String> {
        if let Some(unknown) = arrays.keys().find(|k| !KNOWN.contains(&k.as_str())) {
            return Err(format!(
                "{file}: unexpected array `{unknown}` (known arrays: {})",
                KNOWN.join(", ")
            ));
        }
        let mut take = |name: &str, expected: &str| {
            arrays.remove(name).ok_or_else(|| {
                format!("{file}: missing array `{name}` (expected shape {expected})")
            })
        };
        let t = take("t", "(nt,)")?;
        if t.shape.len() != 1 || t.shape[0] == 0 {
            return Err(format!(
                "{file}: array `t` has shape {}, expected (nt,) with nt >= 1",
                t.shape_string()
            ));
        }
        check_finite(file, "t", &t)?;
        if let Some(k) = t.data.windows(2).position(|w| w[1] <= w[0]) {
            return Err(format!(
                "{file}: array `t` is not strictly increasing: t[{}] = {} <= t[{k}] = {}",
                k + 1,
                t.data[k + 1],
                t.data[k]
            ));
        }
        let nt = t.shape[0];

        let m_arr = take("M", "(nt, n, n) or (n, n)")?;
        let n = match m_arr.shape.as_slice() {
            [a, b, c] if *a == nt && b == c => *b,
            [a, b] if a == b => *a,
            _ => {
                return Err(format!(
                    "{file}: array `M` has shape {}, expected (nt, n, n) with nt = {nt}, or (n, n)",
                    m_arr.shape_string()
                ))
            }
        };
        let mass = table(
            file,
            "M",
            m_arr,
            nt,
            &[Dim::Fixed(n, "n"), Dim::Fixed(n, "n")],
        )?
        .0;
        let damping = table(
            file,
            "C",
            take("C", "(nt, n, n) or (n, n)")?,
            nt,
            &[Dim::Fixed(n, "n"), Dim::Fixed(n, "n")],
        )?
        .0;
        let stiffness = table(
            file,
            "K",
            take("K", "(nt, n, n) or (n, n)")?,
            nt,
            &[Dim::Fixed(n, "n"), Dim::Fixed(n, "n")],
        )?
        .0;
        let (input, m) = table(
            file,
            "B",
            take("B", "(nt, n, m) or (n, m)")?,
            nt,
            &[Dim::Fixed(n, "n"), Dim::Free("m")],
        )?;
        let (output, p) = table(
            file,
            "Cy",
            take("Cy", "(nt, p, n) or (p, n)")?,
            nt,
            &[Dim::Free("p"), Dim::Fixed(n, "n")],
        )?;
        let excitation = match arrays.remove("s") {
            Some(a) => Some(table(file, "s", a, nt, &[Dim::Fixed(n, "n")])?.0),
            None => None,
        };
        let nominal = match arrays.remove("y0") {
            Some(a) => Some(table(file, "y0", a, nt, &[Dim::Fixed(p, "p")])?.0),
            None => None,
        };
        let mut initial = |name: &str| -> Result<Vec<f64>, String> {
            match arrays.remove(name) {
                None => Ok(vec![0.0; n]),
                Some(a) if a.shape == [n] => {
                    check_finite(file, name, &a)?;
                    Ok(a.data)
                }
                Some(a) => Err(format!(
                    "{file}: array `{name}` has shape {}, expected (n,) = ({n},)",
                    a.shape_string()
                )),
            }
        };
        let q0 = initial("q0")?;
        let qd0 = initial("qd0")?;

        // M(t_k) must be non-singular: LU with a relative pivot threshold.
        let mut lu = Lu::new(n);
        for k in 0..mass.slices {
            let slice = mass.slice(k);
            let scale = slice.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
            let tol = scale * n as f64 * f64::EPSILON;
            if n > 0 && lu.factor_with(slice, PivotTol::Absolute(tol)).is_err() {
                let at = if mass.slices == 1 {
                    String::new()
                } else {
                    format!(" at t[{k}] = {} s", t.data[k])
                };
                return Err(format!("{file}: array `M` is singular{at}"));
            }
        }
        Ok(LtvData {
            t: t.data,
            n,
            m,
            p,
            mass,
            damping,
            stiffness,
            input,
            output,
            excitation,
            nominal,
            q0,
            qd0,
        })
    }

    /// Locate `t` on the grid (clamped outside it; see the module doc).
    pub fn locate(&self, t: f64) -> GridPoint {
        let g = &self.t;
        let last = g.len() - 1;
        if last == 0 || t <= g[0] || t.is_nan() {
            return GridPoint { i: 0, w: 0.0 };
        }
        if t >= g[last] {
            return GridPoint { i: last, w: 0.0 };
        }
        let i = interval(g, t);
        GridPoint {
            i,
            w: (t - g[i]) / (g[i + 1] - g[i]),
        }
    }

    /// True if M, C, K do not depend on time.
    pub fn matrices_constant(&self) -> bool {
        self.mass.is_constant() && self.damping.is_constant() && self.stiffness.is_constant()
    }
}

/// The arrays an LTV plant reads.
const KNOWN: [&str; 10] = ["t", "M", "C", "K", "B", "Cy", "s", "y0", "q0", "qd0"];

enum Dim {
    Fixed(usize, &'static str),
    Free(&'static str),
}

/// Check `a` against (nt, dims…) or (dims…); returns the table and the size of
/// the free dimension (0 if none).
fn table(
    file: &str,
    name: &str,
    a: NpyArray,
    nt: usize,
    dims: &[Dim],
) -> Result<(Table, usize), String> {
    let symbolic: Vec<String> = dims
        .iter()
        .map(|d| match d {
            Dim::Fixed(_, s) | Dim::Free(s) => s.to_string(),
        })
        .collect();
    let numeric: Vec<String> = dims
        .iter()
        .map(|d| match d {
            Dim::Fixed(v, _) => v.to_string(),
            Dim::Free(s) => s.to_string(),
        })
        .collect();
    let fmt = |parts: &[String]| {
        if parts.len() == 1 {
            format!("({},)", parts[0])
        } else {
            format!("({})", parts.join(", "))
        }
    };
    let mut with_nt_sym = vec!["nt".to_string()];
    with_nt_sym.extend(symbolic.iter().cloned());
    let mut with_nt_num = vec![nt.to_string()];
    with_nt_num.extend(numeric.iter().cloned());
    let expected = format!(
        "expected {} = {} or {}",
        fmt(&with_nt_sym),
        fmt(&with_nt_num),
        fmt(&numeric)
    );
    let (slices, core) = if a.shape.len() == dims.len() + 1 && a.shape[0] == nt {
        (nt, &a.shape[1..])
    } else if a.shape.len() == dims.len() {
        (1, &a.shape[..])
    } else {
        return Err(format!(
            "{file}: array `{name}` has shape {}, {expected}",
            a.shape_string()
        ));
    };
    let mut free = 0;
    for (d, &got) in dims.iter().zip(core) {
        match d {
            Dim::Fixed(v, _) if *v != got => {
                return Err(format!(
                    "{file}: array `{name}` has shape {}, {expected}",
                    a.shape_string()
                ))
            }
            Dim::Free(_) => free = got,
            _ => {}
        }
    }
    check_finite(file, name, &a)?;
    let len = core.iter().product();
    Ok((
        Table {
            slices,
            len,
            data: a.data,
        },
        free,
    ))
}

fn check_finite(file: &str, name: &str, a: &NpyArray) -> Result<(), String> {
    if let Some(flat) = a.data.iter().position(|v| !v.is_finite()) {
        let mut idx = vec![0; a.shape.len()];
        let mut rem = flat;
        for d in (0..a.shape.len()).rev() {
            idx[d] = rem % a.shape[d];
            rem /= a.shape[d];
        }
        return Err(format!(
            "{file}: array `{name}` has a non-finite value {} at index {}",
            a.data[flat],
            shape_string(&idx)
        ));
    }
    Ok(())
}

/// The unique i with g[i] <= t < g[i+1] on the strictly increasing grid `g`
/// for g[0] < t < g[last]: first guessed as on a uniform grid and corrected
/// by at most four neighbours (the tables' grids are uniform), else by
/// bisection; the same i either way.
fn interval(g: &[f64], t: f64) -> usize {
    let last = g.len() - 1;
    let guess = ((t - g[0]) / (g[last] - g[0]) * last as f64) as usize;
    let mut i = guess.min(last - 1);
    for _ in 0..4 {
        if g[i] > t {
            i -= 1;
        } else if g[i + 1] <= t {
            i += 1;
        } else {
            break;
        }
    }
    if g[i] <= t && t < g[i + 1] {
        i
    } else {
        g.partition_point(|&x| x <= t) - 1
    }
}

#[cfg(test)]
mod tests {
    use super::interval;

    #[test]
    fn the_interval_guessed_on_a_uniform_grid_is_the_one_bisection_finds_on_any_grid() {
        let uniform: Vec<f64> = (0..601).map(|k| 0.1 + k as f64 * 0.0025).collect();
        let graded: Vec<f64> = (0..50).map(|k| (k as f64 * 0.1).exp()).collect();
        let uneven = vec![0.0, 1e-3, 0.5, 0.5000001, 0.9, 3.0, 3.5];
        for g in [&uniform, &graded, &uneven] {
            let (a, b) = (g[0], g[g.len() - 1]);
            let mut ts: Vec<f64> = (1..4000).map(|k| a + (b - a) * k as f64 / 4000.0).collect();
            for &x in &g[1..g.len() - 1] {
                ts.extend([x, x.next_down(), x.next_up()]);
            }
            ts.push(a.next_up());
            ts.push(b.next_down());
            for t in ts {
                assert_eq!(
                    interval(g, t),
                    g.partition_point(|&x| x <= t) - 1,
                    "t = {t}"
                );
            }
        }
    }
}
