//! NumPy `.npy` / `.npz` reading and writing for numeric arrays.
//!
//! Contract:
//! - [`read_npz`] reads a `.npz` (a zip archive, stored or deflated, of
//!   `NAME.npy` members, as written by `numpy.savez` and
//!   `numpy.savez_compressed`) into a map `NAME -> ` [`NpyArray`]. Every array
//!   is converted to `f64`: accepted dtypes are `f8`, `f4`, `i8`, `i4`
//!   (little- or big-endian, `<`, `>`, `=`, `|`), integers converted exactly
//!   when |v| < 2⁵³. Any other dtype (complex, object, strings, bool,
//!   structured) is an error.
//! - NPY header versions 1.0, 2.0 and 3.0 are accepted (the header is the
//!   Python dict literal `{'descr': …, 'fortran_order': …, 'shape': (…), }`).
//! - Data are returned in C (row-major) order; a `fortran_order: True` array is
//!   transposed into C order on reading, so [`NpyArray::data`] is always C
//!   order.
//! - Errors ([`NpzError`]) name the file and, where there is one, the array.
//! - Limits (checked before anything is allocated): an array holds at most
//!   [`MAX_ARRAY_BYTES`] (1 GiB) of data, the shape's element count is
//!   computed with checked multiplication (a shape that overflows is an
//!   error), a `.npz` file or a decompressed member is at most
//!   [`MAX_ARRAY_BYTES`] plus its header; a member's declared size is not
//!   trusted for allocation.
//! - [`write_npz`] writes little-endian `<f8` C-order arrays in NPY 1.0
//!   format, deflate-compressed, readable by `numpy.load`.

use std::collections::BTreeMap;
use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// A dense n-dimensional array of f64 in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// Shape; `[]` for a 0-d (scalar) array.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values, last index fastest.
    pub data: Vec<f64>,
}

impl NpyArray {
    /// An array of `shape` holding `data` (C order); panics if the lengths
    /// disagree (a programming error, not a data error).
    pub fn new(shape: Vec<usize>, data: Vec<f64>) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "NpyArray::new: shape {shape:?} does not match {} values",
            data.len()
        );
        NpyArray { shape, data }
    }

    /// The shape as Python prints it: `(3, 2)`, `(4,)`, `()`.
    pub fn shape_string(&self) -> String {
        shape_string(&self.shape)
    }
}

/// Format a shape as Python does: `(3, 2)`, `(4,)`, `()`.
pub fn shape_string(shape: &[usize]) -> String {
    match shape.len() {
        0 => "()".to_string(),
        1 => format!("({},)", shape[0]),
        _ => {
            let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
            format!("({})", parts.join(", "))
        }
    }
}

/// An error reading or writing a .npz/.npy file.
#[derive(Debug, Clone, PartialEq)]
pub struct NpzError {
    pub file: PathBuf,
    /// The array (member name without `.npy`), if the error is about one.
    pub array: Option<String>,
    pub message: String,
}

impl fmt::Display for NpzError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = self
            .file
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| self.file.display().to_string());
        match &self.array {
            Some(a) => write!(f, "{name}: array `{a}`: {}", self.message),
            None => write!(f, "{name}: {}", self.message),
        }
    }
}

impl std::error::Error for NpzError {}

fn err(file: &Path, array: Option<&str>, message: impl Into<String>) -> NpzError {
    NpzError {
        file: file.to_path_buf(),
        array: array.map(str::to_string),
        message: message.into(),
    }
}

/// Most bytes of data of one array (a documented limit: 1 GiB).
pub const MAX_ARRAY_BYTES: usize = 1 << 30;

/// Most bytes of a `.npz`/`.npy` file or of one decompressed member: an
/// array's data plus room for its header.
const MAX_FILE_BYTES: u64 = MAX_ARRAY_BYTES as u64 + (1 << 20);

/// Read a whole file of at most [`MAX_FILE_BYTES`].
fn read_bounded(path: &Path) -> Result<Vec<u8>, NpzError> {
    let f = std::fs::File::open(path).map_err(|e| err(path, None, format!("cannot read: {e}")))?;
    let mut bytes = Vec::new();
    f.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| err(path, None, format!("cannot read: {e}")))?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(err(
            path,
            None,
            format!("file larger than the limit of {MAX_FILE_BYTES} bytes"),
        ));
    }
    Ok(bytes)
}

/// Read every `.npy` member of the `.npz` file at `path` (see the module
/// contract). Members not ending in `.npy` are ignored.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, NpyArray>, NpzError> {
    let bytes = read_bounded(path)?;
    read_npz_bytes(path, &bytes)
}

/// [`read_npz`] on bytes in memory; `path` is only used in error messages.
pub fn read_npz_bytes(path: &Path, bytes: &[u8]) -> Result<BTreeMap<String, NpyArray>, NpzError> {
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| err(path, None, format!("not a valid .npz (zip) archive: {e}")))?;
    let mut out = BTreeMap::new();
    for i in 0..archive.len() {
        let mut member = archive
            .by_index(i)
            .map_err(|e| err(path, None, format!("cannot open zip member {i}: {e}")))?;
        let name = member.name().to_string();
        let Some(array) = name.strip_suffix(".npy") else {
            continue;
        };
        let array = array.to_string();
        // the declared size is not trusted: at most what the archive could
        // hold at a generous compression ratio, and never above the limit
        let declared = member.size().min(MAX_FILE_BYTES);
        let plausible = (bytes.len() as u64).saturating_mul(1024);
        let mut buf = Vec::with_capacity(declared.min(plausible) as usize);
        (&mut member)
            .take(MAX_FILE_BYTES + 1)
            .read_to_end(&mut buf)
            .map_err(|e| err(path, Some(&array), format!("cannot decompress: {e}")))?;
        if buf.len() as u64 > MAX_FILE_BYTES {
            return Err(err(
                path,
                Some(&array),
                format!("decompressed member larger than the limit of {MAX_FILE_BYTES} bytes"),
            ));
        }
        let parsed = parse_npy(&buf).map_err(|m| err(path, Some(&array), m))?;
        out.insert(array, parsed);
    }
    Ok(out)
}

/// Read a single `.npy` file.
pub fn read_npy(path: &Path) -> Result<NpyArray, NpzError> {
    let bytes = read_bounded(path)?;
    parse_npy(&bytes).map_err(|m| err(path, None, m))
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Dtype {
    F8,
    F4,
    I8,
    I4,
}

impl Dtype {
    fn size(self) -> usize {
        match self {
            Dtype::F8 | Dtype::I8 => 8,
            Dtype::F4 | Dtype::I4 => 4,
        }
    }
}

/// Parse the bytes of one `.npy` file; the error is a bare message (the
/// caller adds file and array).
pub fn parse_npy(bytes: &[u8]) -> Result<NpyArray, String> {
    const MAGIC: &[u8] = b"\x93NUMPY";
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err("not an NPY array (bad magic string)".into());
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (header_len, start): (usize, usize) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err("truncated NPY header".into());
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        _ => return Err(format!("unsupported NPY format version {major}.{minor}")),
    };
    let end = start
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or("truncated NPY header")?;
    let header = std::str::from_utf8(&bytes[start..end])
        .map_err(|_| "NPY header is not valid text".to_string())?;
    let header = Header::parse(header)?;
    let (dtype, big_endian) = parse_descr(&header.descr)?;
    let too_big = || {
        format!(
            "shape {} of {} is larger than the limit of {MAX_ARRAY_BYTES} bytes of data",
            shape_string(&header.shape),
            header.descr
        )
    };
    let count = header
        .shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(too_big)?;
    let body = &bytes[end..];
    let need = count
        .checked_mul(dtype.size())
        .filter(|&b| b <= MAX_ARRAY_BYTES)
        .ok_or_else(too_big)?;
    if body.len() < need {
        return Err(format!(
            "data truncated: shape {} of {} needs {need} bytes, found {}",
            shape_string(&header.shape),
            header.descr,
            body.len()
        ));
    }
    let mut data = Vec::with_capacity(count);
    for chunk in body[..need].chunks_exact(dtype.size()) {
        let v = match dtype {
            Dtype::F8 => {
                let b: [u8; 8] = chunk.try_into().expect("chunk of 8");
                if big_endian {
                    f64::from_be_bytes(b)
                } else {
                    f64::from_le_bytes(b)
                }
            }
            Dtype::F4 => {
                let b: [u8; 4] = chunk.try_into().expect("chunk of 4");
                (if big_endian {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                }) as f64
            }
            Dtype::I8 => {
                let b: [u8; 8] = chunk.try_into().expect("chunk of 8");
                let i = if big_endian {
                    i64::from_be_bytes(b)
                } else {
                    i64::from_le_bytes(b)
                };
                if i.unsigned_abs() > (1u64 << 53) {
                    return Err(format!(
                        "int64 value {i} is not exactly representable as f64"
                    ));
                }
                i as f64
            }
            Dtype::I4 => {
                let b: [u8; 4] = chunk.try_into().expect("chunk of 4");
                (if big_endian {
                    i32::from_be_bytes(b)
                } else {
                    i32::from_le_bytes(b)
                }) as f64
            }
        };
        data.push(v);
    }
    if header.fortran_order && header.shape.len() > 1 {
        data = fortran_to_c(&header.shape, &data);
    }
    Ok(NpyArray {
        shape: header.shape,
        data,
    })
}

/// Reorder column-major (first index fastest) data into row-major order.
fn fortran_to_c(shape: &[usize], f: &[f64]) -> Vec<f64> {
    let nd = shape.len();
    let mut c = vec![0.0; f.len()];
    let mut idx = vec![0usize; nd];
    for (ci, slot) in c.iter_mut().enumerate() {
        // C-order multi-index of ci
        let mut rem = ci;
        for d in (0..nd).rev() {
            idx[d] = rem % shape[d];
            rem /= shape[d];
        }
        // Fortran offset
        let mut off = 0;
        let mut stride = 1;
        for d in 0..nd {
            off += idx[d] * stride;
            stride *= shape[d];
        }
        *slot = f[off];
    }
    c
}

fn parse_descr(descr: &str) -> Result<(Dtype, bool), String> {
    let (order, code) = match descr.chars().next() {
        Some(c @ ('<' | '>' | '=' | '|')) => (c, &descr[1..]),
        _ => ('=', descr),
    };
    let dtype = match code {
        "f8" => Dtype::F8,
        "f4" => Dtype::F4,
        "i8" => Dtype::I8,
        "i4" => Dtype::I4,
        _ => {
            return Err(format!(
                "unsupported dtype '{descr}' (expected float64 '<f8', or '<f4', '<i8', '<i4')"
            ))
        }
    };
    let big = order == '>' || (order == '=' && cfg!(target_endian = "big"));
    Ok((dtype, big))
}

/// The three keys of an NPY header.
struct Header {
    descr: String,
    fortran_order: bool,
    shape: Vec<usize>,
}

impl Header {
    /// Parse the Python dict literal of an NPY header.
    fn parse(text: &str) -> Result<Header, String> {
        let mut p = Lexer {
            s: text.as_bytes(),
            i: 0,
        };
        let bad = |what: &str| format!("malformed NPY header ({what}): {}", text.trim_end());
        let mut descr = None;
        let mut fortran = None;
        let mut shape = None;
        p.skip_ws();
        if !p.eat(b'{') {
            return Err(bad("expected '{'"));
        }
        loop {
            p.skip_ws();
            if p.eat(b'}') {
                break;
            }
            let key = p.string().ok_or_else(|| bad("expected a quoted key"))?;
            p.skip_ws();
            if !p.eat(b':') {
                return Err(bad("expected ':'"));
            }
            p.skip_ws();
            match key.as_str() {
                "descr" => {
                    descr = Some(
                        p.string()
                            .ok_or_else(|| bad("descr must be a simple dtype string"))?,
                    )
                }
                "fortran_order" => {
                    fortran = Some(if p.word("True") {
                        true
                    } else if p.word("False") {
                        false
                    } else {
                        return Err(bad("fortran_order must be True or False"));
                    })
                }
                "shape" => shape = Some(p.tuple().ok_or_else(|| bad("shape must be a tuple"))?),
                other => return Err(bad(&format!("unknown key '{other}'"))),
            }
            p.skip_ws();
            if p.eat(b',') {
                continue;
            }
            p.skip_ws();
            if p.eat(b'}') {
                break;
            }
            return Err(bad("expected ',' or '}'"));
        }
        Ok(Header {
            descr: descr.ok_or_else(|| bad("missing 'descr'"))?,
            fortran_order: fortran.ok_or_else(|| bad("missing 'fortran_order'"))?,
            shape: shape.ok_or_else(|| bad("missing 'shape'"))?,
        })
    }
}

struct Lexer<'a> {
    s: &'a [u8],
    i: usize,
}

impl Lexer<'_> {
    fn skip_ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
            self.i += 1;
        }
    }
    fn eat(&mut self, c: u8) -> bool {
        if self.s.get(self.i) == Some(&c) {
            self.i += 1;
            true
        } else {
            false
        }
    }
    fn word(&mut self, w: &str) -> bool {
        if self.s[self.i..].starts_with(w.as_bytes()) {
            self.i += w.len();
            true
        } else {
            false
        }
    }
    fn string(&mut self) -> Option<String> {
        let q = *self.s.get(self.i)?;
        if q != b'\'' && q != b'"' {
            return None;
        }
        let start = self.i + 1;
        let len = self.s[start..].iter().position(|&c| c == q)?;
        self.i = start + len + 1;
        String::from_utf8(self.s[start..start + len].to_vec()).ok()
    }
    fn tuple(&mut self) -> Option<Vec<usize>> {
        if !self.eat(b'(') {
            return None;
        }
        let mut dims = Vec::new();
        loop {
            self.skip_ws();
            if self.eat(b')') {
                return Some(dims);
            }
            let start = self.i;
            while self.i < self.s.len() && self.s[self.i].is_ascii_digit() {
                self.i += 1;
            }
            if start == self.i {
                return None;
            }
            // Python 2 era headers may write `3L`.
            let digits = std::str::from_utf8(&self.s[start..self.i]).ok()?;
            dims.push(digits.parse().ok()?);
            self.eat(b'L');
            self.skip_ws();
            if !self.eat(b',') {
                self.skip_ws();
                if self.eat(b')') {
                    return Some(dims);
                }
                return None;
            }
        }
    }
}

/// The bytes of an NPY 1.0 file holding `a` as little-endian `<f8` in C order.
pub fn npy_bytes(a: &NpyArray) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': {}, }}",
        a.shape_string()
    );
    // magic(6) + version(2) + len(2) + header + '\n' padded to a multiple of 64
    let unpadded = 10 + header.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    header.extend(std::iter::repeat_n(' ', pad));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 8 * a.data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in &a.data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Write `arrays` (name, array) as a deflated `.npz` at `path` (see the module
/// contract). Names must be unique and non-empty.
pub fn write_npz(path: &Path, arrays: &[(&str, &NpyArray)]) -> Result<(), NpzError> {
    let bytes = npz_bytes(path, arrays)?;
    std::fs::write(path, bytes).map_err(|e| err(path, None, format!("cannot write: {e}")))
}

/// The bytes of a `.npz` holding `arrays`; `path` only names errors.
pub fn npz_bytes(path: &Path, arrays: &[(&str, &NpyArray)]) -> Result<Vec<u8>, NpzError> {
    npz_bytes_with_files(path, arrays, &[])
}

/// Write `arrays` and the raw members `files` (name with its extension,
/// bytes; e.g. a JSON description) as a deflated `.npz` at `path`.
/// [`read_npz`] ignores members not ending in `.npy`; `numpy.load` gives
/// them as bytes.
pub fn write_npz_with_files(
    path: &Path,
    arrays: &[(&str, &NpyArray)],
    files: &[(&str, &[u8])],
) -> Result<(), NpzError> {
    let bytes = npz_bytes_with_files(path, arrays, files)?;
    std::fs::write(path, bytes).map_err(|e| err(path, None, format!("cannot write: {e}")))
}

/// The bytes of a `.npz` holding `arrays` and the raw members `files`.
pub fn npz_bytes_with_files(
    path: &Path,
    arrays: &[(&str, &NpyArray)],
    files: &[(&str, &[u8])],
) -> Result<Vec<u8>, NpzError> {
    let mut zipw = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    let mut seen = std::collections::BTreeSet::new();
    for (name, a) in arrays {
        if name.is_empty() || !seen.insert(*name) {
            return Err(err(
                path,
                Some(name),
                "array names must be unique and non-empty",
            ));
        }
        zipw.start_file(format!("{name}.npy"), options)
            .map_err(|e| err(path, Some(name), format!("zip error: {e}")))?;
        zipw.write_all(&npy_bytes(a))
            .map_err(|e| err(path, Some(name), format!("zip error: {e}")))?;
    }
    for (name, bytes) in files {
        if name.ends_with(".npy") || !seen.insert(*name) {
            return Err(err(
                path,
                Some(name),
                "raw member names must be unique and not end in .npy",
            ));
        }
        zipw.start_file(*name, options)
            .map_err(|e| err(path, Some(name), format!("zip error: {e}")))?;
        zipw.write_all(bytes)
            .map_err(|e| err(path, Some(name), format!("zip error: {e}")))?;
    }
    let cursor = zipw
        .finish()
        .map_err(|e| err(path, None, format!("zip error: {e}")))?;
    Ok(cursor.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy_with_header(header: &str, body: &[u8], major: u8) -> Vec<u8> {
        let mut out = b"\x93NUMPY".to_vec();
        out.push(major);
        out.push(0);
        if major == 1 {
            out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        } else {
            out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        }
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(body);
        out
    }

    #[test]
    fn written_npz_reads_back_bit_identical() {
        let a = NpyArray::new(vec![2, 3], vec![1.0, -2.5, 3.25, 1e-300, f64::MAX, 0.1]);
        let s = NpyArray::new(vec![], vec![7.0]);
        let v = NpyArray::new(vec![0], vec![]);
        let p = Path::new("roundtrip.npz");
        let bytes = npz_bytes(p, &[("a", &a), ("s", &s), ("v", &v)]).unwrap();
        let back = read_npz_bytes(p, &bytes).unwrap();
        assert_eq!(back["a"], a);
        assert_eq!(back["s"], s);
        assert_eq!(back["v"], v);
        assert_eq!(
            back["a"]
                .data
                .iter()
                .map(|x| x.to_bits())
                .collect::<Vec<_>>(),
            a.data.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn npy_header_is_padded_to_64_bytes() {
        let a = NpyArray::new(vec![3], vec![1.0, 2.0, 3.0]);
        let b = npy_bytes(&a);
        let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hl) % 64, 0);
        assert_eq!(b[10 + hl - 1], b'\n');
    }

    #[test]
    fn fortran_order_is_transposed_into_c_order() {
        // The 2x3 matrix [[1,2,3],[4,5,6]] in column-major order: 1 4 2 5 3 6.
        let body: Vec<u8> = [1.0f64, 4.0, 2.0, 5.0, 3.0, 6.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let b = npy_with_header(
            "{'descr': '<f8', 'fortran_order': True, 'shape': (2, 3), }\n",
            &body,
            1,
        );
        let a = parse_npy(&b).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }

    #[test]
    fn version_2_header_and_other_dtypes_convert_to_f64() {
        let body: Vec<u8> = [1i32, -2, 3].iter().flat_map(|v| v.to_le_bytes()).collect();
        let b = npy_with_header(
            "{'descr': '<i4', 'fortran_order': False, 'shape': (3,)}",
            &body,
            2,
        );
        assert_eq!(parse_npy(&b).unwrap().data, vec![1.0, -2.0, 3.0]);
        let body: Vec<u8> = [0.5f32, 2.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        let b = npy_with_header(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }",
            &body,
            3,
        );
        assert_eq!(parse_npy(&b).unwrap().data, vec![0.5, 2.0]);
        let body: Vec<u8> = [-7i64].iter().flat_map(|v| v.to_le_bytes()).collect();
        let b = npy_with_header(
            "{'descr': '<i8', 'fortran_order': False, 'shape': (1,), }",
            &body,
            1,
        );
        assert_eq!(parse_npy(&b).unwrap().data, vec![-7.0]);
        let body: Vec<u8> = [2.5f64].iter().flat_map(|v| v.to_be_bytes()).collect();
        let b = npy_with_header(
            "{'descr': '>f8', 'fortran_order': False, 'shape': (1,), }",
            &body,
            1,
        );
        assert_eq!(parse_npy(&b).unwrap().data, vec![2.5]);
    }

    #[test]
    fn unsupported_dtype_and_truncation_are_reported() {
        let b = npy_with_header(
            "{'descr': '<c16', 'fortran_order': False, 'shape': (1,), }",
            &[0; 16],
            1,
        );
        assert!(parse_npy(&b)
            .unwrap_err()
            .contains("unsupported dtype '<c16'"));
        let b = npy_with_header(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }",
            &[0; 8],
            1,
        );
        assert!(parse_npy(&b).unwrap_err().contains("data truncated"));
        assert!(parse_npy(b"hello world").unwrap_err().contains("bad magic"));
    }

    #[test]
    fn errors_name_the_file_and_the_array() {
        let p = Path::new("/some/dir/data.npz");
        let mut zipw = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        zipw.start_file("K.npy", zip::write::SimpleFileOptions::default())
            .unwrap();
        zipw.write_all(b"garbage").unwrap();
        let bytes = zipw.finish().unwrap().into_inner();
        let e = read_npz_bytes(p, &bytes).unwrap_err();
        assert_eq!(e.array.as_deref(), Some("K"));
        assert!(e.to_string().starts_with("data.npz: array `K`: "), "{e}");
        let e = read_npz_bytes(p, b"not a zip").unwrap_err();
        assert!(
            e.to_string().starts_with("data.npz: not a valid .npz"),
            "{e}"
        );
    }

    #[test]
    fn shapes_that_overflow_or_exceed_the_limit_are_refused_before_allocating() {
        // 2^32 · 2^32 wraps to 0 in unchecked usize arithmetic: an "empty"
        // array that is not
        for shape in [
            "(4294967296, 4294967296)",
            "(18446744073709551615,)",
            "(3, 6148914691236517206)",
        ] {
            let b = npy_with_header(
                &format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}"),
                &[0; 8],
                1,
            );
            let e = parse_npy(&b).unwrap_err();
            assert!(e.contains("larger than the limit"), "{shape}: {e}");
        }
        // 1 GiB + 8 bytes of declared data
        let b = npy_with_header(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (134217729,), }",
            &[0; 8],
            1,
        );
        assert!(parse_npy(&b).unwrap_err().contains("larger than the limit"));
        // a zero-sized dimension with a finite product is a valid empty array
        let b = npy_with_header(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (0, 3), }",
            &[],
            1,
        );
        assert_eq!(parse_npy(&b).unwrap().data.len(), 0);
    }

    #[test]
    fn a_zip_member_declaring_4_gb_is_not_preallocated() {
        // a stored member whose local and central headers claim 4 GB - 1
        let a = NpyArray::new(vec![2], vec![1.0, 2.0]);
        let p = Path::new("big.npz");
        let mut bytes = npz_bytes(p, &[("a", &a)]).unwrap();
        let npy_len = npy_bytes(&a).len() as u32;
        // patch every uncompressed-size field equal to the true size
        let sig_local = [0x50, 0x4b, 0x03, 0x04];
        let sig_central = [0x50, 0x4b, 0x01, 0x02];
        let mut patched = 0;
        for i in 0..bytes.len().saturating_sub(30) {
            let off = if bytes[i..i + 4] == sig_local {
                22
            } else if bytes[i..i + 4] == sig_central {
                24
            } else {
                continue;
            };
            if u32::from_le_bytes(bytes[i + off..i + off + 4].try_into().unwrap()) == npy_len {
                bytes[i + off..i + off + 4].copy_from_slice(&u32::MAX.to_le_bytes());
                patched += 1;
            }
        }
        assert!(patched >= 1, "no size field patched");
        // an error or the array: never an allocation of 4 GB (the test
        // process would abort)
        if let Ok(m) = read_npz_bytes(p, &bytes) {
            assert_eq!(m["a"], a);
        }
    }

    #[test]
    fn shape_strings_follow_python() {
        assert_eq!(shape_string(&[]), "()");
        assert_eq!(shape_string(&[4]), "(4,)");
        assert_eq!(shape_string(&[3, 2, 3]), "(3, 2, 3)");
    }
}
