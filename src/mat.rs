//! A small MATLAB level 5 MAT-file writer (uncompressed), for the
//! linearisation export (`flexplant linearize … --out FILE.mat`).
//!
//! Contract:
//! - 128-byte header (116 bytes of text, zero subsystem offset, version
//!   0x0100, endian indicator `IM`: little-endian), then one `miMATRIX`
//!   element per variable, each sub-element padded to 8 bytes.
//! - Numeric variables are `mxDOUBLE_CLASS` with `miDOUBLE` real data in
//!   column-major (first index fastest) order; a C-order array of shape
//!   (d0, d1, …) is written with the same dimensions (so `scipy.io.loadmat`
//!   returns the same shape and values); a 1-D array of length n becomes a
//!   1×n row, a 0-d array a 1×1.
//! - Text variables are `mxCHAR_CLASS` character matrices (one row per
//!   string, padded with blanks, `miUINT16` UTF-16 code units).
//! - Variable names must be MATLAB identifiers (a letter, then letters,
//!   digits, `_`; at most 63 characters).

use std::path::Path;

use crate::npz::NpyArray;

/// One variable of a MAT-file.
#[derive(Clone, Debug, PartialEq)]
pub enum MatValue {
    /// A real double array in C order (the [`NpyArray`] of the `.npz`).
    Double(NpyArray),
    /// Strings as the rows of a blank-padded char matrix.
    Text(Vec<String>),
}

const MI_INT8: u32 = 1;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_DOUBLE: u32 = 9;
const MI_MATRIX: u32 = 14;
const MX_CHAR_CLASS: u32 = 4;
const MX_DOUBLE_CLASS: u32 = 6;

/// True if `name` is a valid MATLAB variable name.
pub fn valid_name(name: &str) -> bool {
    name.len() <= 63
        && name.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Append one tagged data element (tag, data, zero padding to 8 bytes).
fn element(out: &mut Vec<u8>, ty: u32, data: &[u8]) {
    out.extend_from_slice(&ty.to_le_bytes());
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
    out.resize(out.len() + (8 - data.len() % 8) % 8, 0);
}

/// Column-major copy of C-order `data` of `shape`.
fn column_major(shape: &[usize], data: &[f64]) -> Vec<f64> {
    let nd = shape.len();
    if nd < 2 {
        return data.to_vec();
    }
    let mut out = vec![0.0; data.len()];
    let mut idx = vec![0usize; nd];
    for (ci, &v) in data.iter().enumerate() {
        let mut rem = ci;
        for d in (0..nd).rev() {
            idx[d] = rem % shape[d];
            rem /= shape[d];
        }
        let (mut off, mut stride) = (0, 1);
        for d in 0..nd {
            off += idx[d] * stride;
            stride *= shape[d];
        }
        out[off] = v;
    }
    out
}

/// The `miMATRIX` element of one variable.
fn matrix(name: &str, value: &MatValue) -> Vec<u8> {
    let mut body = Vec::new();
    let (class, dims, data): (u32, Vec<usize>, Vec<u8>) = match value {
        MatValue::Double(a) => {
            let dims = match a.shape.len() {
                0 => vec![1, 1],
                1 => vec![1, a.shape[0]],
                _ => a.shape.clone(),
            };
            let bytes = column_major(&a.shape, &a.data)
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            (MX_DOUBLE_CLASS, dims, bytes)
        }
        MatValue::Text(rows) => {
            let units: Vec<Vec<u16>> = rows.iter().map(|s| s.encode_utf16().collect()).collect();
            let width = units.iter().map(Vec::len).max().unwrap_or(0);
            let mut bytes = Vec::with_capacity(2 * width * rows.len());
            for c in 0..width {
                for r in &units {
                    let u = r.get(c).copied().unwrap_or(b' ' as u16);
                    bytes.extend_from_slice(&u.to_le_bytes());
                }
            }
            (MX_CHAR_CLASS, vec![rows.len(), width], bytes)
        }
    };
    let mut flags = Vec::with_capacity(8);
    flags.extend_from_slice(&class.to_le_bytes());
    flags.extend_from_slice(&0u32.to_le_bytes());
    element(&mut body, MI_UINT32, &flags);
    let d: Vec<u8> = dims
        .iter()
        .flat_map(|&x| (x as i32).to_le_bytes())
        .collect();
    element(&mut body, MI_INT32, &d);
    element(&mut body, MI_INT8, name.as_bytes());
    let ty = if class == MX_CHAR_CLASS {
        MI_UINT16
    } else {
        MI_DOUBLE
    };
    element(&mut body, ty, &data);
    let mut out = Vec::with_capacity(body.len() + 8);
    element(&mut out, MI_MATRIX, &body);
    out
}

/// The bytes of a level 5 MAT-file holding `vars` (name, value); errors: an
/// invalid or repeated name, an array too large for the format's 32-bit
/// sizes.
pub fn mat_bytes(vars: &[(&str, MatValue)]) -> Result<Vec<u8>, String> {
    let mut text = format!(
        "MATLAB 5.0 MAT-file, Platform: flexplant {}, Created by: flexplant linearize",
        env!("CARGO_PKG_VERSION")
    )
    .into_bytes();
    text.resize(116, b' ');
    let mut out = text;
    out.extend_from_slice(&[0u8; 8]);
    out.extend_from_slice(&0x0100u16.to_le_bytes());
    out.extend_from_slice(b"IM");
    let mut seen = std::collections::BTreeSet::new();
    for (name, v) in vars {
        if !valid_name(name) || !seen.insert(*name) {
            return Err(format!(
                "variable `{name}`: not a MATLAB identifier or repeated"
            ));
        }
        let m = matrix(name, v);
        if m.len() > u32::MAX as usize {
            return Err(format!("variable `{name}`: too large for a MAT-file"));
        }
        out.extend_from_slice(&m);
    }
    Ok(out)
}

/// Write `vars` as a MAT-file at `path`.
pub fn write_mat(path: &Path, vars: &[(&str, MatValue)]) -> Result<(), String> {
    let bytes = mat_bytes(vars).map_err(|e| format!("{}: {e}", path.display()))?;
    std::fs::write(path, bytes).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_128_bytes_little_endian_version_1() {
        let b = mat_bytes(&[]).unwrap();
        assert_eq!(b.len(), 128);
        assert!(b.starts_with(b"MATLAB 5.0 MAT-file"));
        assert_eq!(&b[124..126], &[0x00, 0x01]);
        assert_eq!(&b[126..128], b"IM");
    }

    #[test]
    fn a_2x3_double_is_written_column_major_with_padded_elements() {
        let a = NpyArray::new(vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let b = mat_bytes(&[("A", MatValue::Double(a))]).unwrap();
        let e = &b[128..];
        let u32_at = |i: usize| u32::from_le_bytes(e[i..i + 4].try_into().unwrap());
        assert_eq!(u32_at(0), MI_MATRIX);
        assert_eq!(u32_at(4) as usize, e.len() - 8);
        // flags (16) + dims (16) + name (8 + 8) + data (8 + 48)
        assert_eq!(u32_at(4), 16 + 16 + 16 + 56);
        assert_eq!(u32_at(8 + 8), MX_DOUBLE_CLASS);
        let data: Vec<f64> = e[e.len() - 48..]
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(data, vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
        assert_eq!(b.len() % 8, 0);
    }

    #[test]
    fn invalid_and_repeated_names_are_rejected() {
        let s = || MatValue::Double(NpyArray::new(vec![], vec![1.0]));
        assert!(mat_bytes(&[("1a", s())]).is_err());
        assert!(mat_bytes(&[("a.b", s())]).is_err());
        assert!(mat_bytes(&[("a", s()), ("a", s())]).is_err());
        assert!(mat_bytes(&[("a_1", s())]).is_ok());
    }
}
