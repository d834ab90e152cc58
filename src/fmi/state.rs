//! FMU state snapshots and their pointer-free serialised form.
//!
//! Layout (all little-endian), version 1:
//!
//! | bytes | field |
//! |---|---|
//! | 8 | magic `FLXPSTAT` |
//! | 4 | format version (u32) |
//! | 8 | total length in bytes (u64), must equal the buffer size |
//! | 4 + g | GUID length (u32) and UTF-8 bytes |
//! | 1 | FMI state code ([`State::code`]) |
//! | 1 | terminated flag (0/1) |
//! | 1 | stop time defined (0/1) |
//! | 4 × 8 | time, start time, stop time, last successful time (f64) |
//! | 8 + 8n | number of values (u64), values (f64) |
//! | 8 + 8m | plant state length (u64), plant state (f64) |
//! | 8 | FNV-1a-128 (low 64 bits) of every byte before it |

use super::gate::State;
use model_description::fnv1a_128;

pub const MAGIC: &[u8; 8] = b"FLXPSTAT";
pub const VERSION: u32 = 1;

/// A snapshot of an instance: everything needed to continue from it.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    pub state: State,
    pub terminated: bool,
    pub time: f64,
    pub start_time: f64,
    pub stop_time: Option<f64>,
    pub last_successful_time: f64,
    /// `values[vr]`
    pub values: Vec<f64>,
    /// `PlantInstance::save_state` output
    pub plant: Vec<f64>,
}

impl Snapshot {
    /// Size of [`Snapshot::serialize`]'s output for `guid`.
    pub fn serialized_size(&self, guid: &str) -> usize {
        8 + 4
            + 8
            + 4
            + guid.len()
            + 3
            + 32
            + 8
            + 8 * self.values.len()
            + 8
            + 8 * self.plant.len()
            + 8
    }

    /// Append the serialised form to `out` (see the module table).
    pub fn serialize(&self, guid: &str, out: &mut Vec<u8>) {
        let start = out.len();
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(self.serialized_size(guid) as u64).to_le_bytes());
        out.extend_from_slice(&(guid.len() as u32).to_le_bytes());
        out.extend_from_slice(guid.as_bytes());
        out.push(self.state.code());
        out.push(self.terminated as u8);
        out.push(self.stop_time.is_some() as u8);
        for x in [
            self.time,
            self.start_time,
            self.stop_time.unwrap_or(0.0),
            self.last_successful_time,
        ] {
            out.extend_from_slice(&x.to_le_bytes());
        }
        for list in [&self.values, &self.plant] {
            out.extend_from_slice(&(list.len() as u64).to_le_bytes());
            for x in list.iter() {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        let sum = fnv1a_128(&out[start..]) as u64;
        out.extend_from_slice(&sum.to_le_bytes());
    }

    /// Parse a serialised snapshot written for the model `guid` with
    /// `n_values` variables. Every failure says what was expected and found.
    pub fn deserialize(bytes: &[u8], guid: &str, n_values: usize) -> Result<Snapshot, String> {
        let mut r = Reader { b: bytes, at: 0 };
        let magic = r.take(8)?;
        if magic != MAGIC {
            return Err(format!(
                "expected a flexplant FMU state (magic \"FLXPSTAT\") but the first bytes were {:?}",
                String::from_utf8_lossy(magic)
            ));
        }
        let version = r.u32()?;
        if version != VERSION {
            return Err(format!(
                "expected state format version {VERSION} but was {version}"
            ));
        }
        let total = r.u64()?;
        if total != bytes.len() as u64 {
            return Err(format!(
                "expected {total} bytes (as recorded in the state) but was given {}",
                bytes.len()
            ));
        }
        let sum_at = bytes.len() - 8; // total >= header size checked by take()
        let recorded = u64::from_le_bytes(bytes[sum_at..].try_into().map_err(|_| "short")?);
        let actual = fnv1a_128(&bytes[..sum_at]) as u64;
        if recorded != actual {
            return Err(format!(
                "checksum mismatch: expected {recorded:#018x} but the bytes hash to {actual:#018x} (corrupted state)"
            ));
        }
        let glen = r.u32()? as usize;
        let g = r.take(glen)?;
        if g != guid.as_bytes() {
            return Err(format!(
                "the state belongs to a model with GUID {} but this model's GUID is {guid}",
                String::from_utf8_lossy(g)
            ));
        }
        let code = r.u8()?;
        let state = State::from_code(code)
            .ok_or_else(|| format!("expected an FMI state code 0..9 but was {code}"))?;
        let terminated = r.u8()? != 0;
        let has_stop = r.u8()? != 0;
        let time = r.f64()?;
        let start_time = r.f64()?;
        let stop = r.f64()?;
        let last_successful_time = r.f64()?;
        let values = r.f64s()?;
        if values.len() != n_values {
            return Err(format!(
                "expected {n_values} values but the state holds {}",
                values.len()
            ));
        }
        let plant = r.f64s()?;
        if r.at != sum_at {
            return Err(format!(
                "expected the checksum at byte {} but the fields end at byte {}",
                sum_at, r.at
            ));
        }
        Ok(Snapshot {
            state,
            terminated,
            time,
            start_time,
            stop_time: has_stop.then_some(stop),
            last_successful_time,
            values,
            plant,
        })
    }
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.b.len());
        match end {
            Some(e) => {
                let s = &self.b[self.at..e];
                self.at = e;
                Ok(s)
            }
            None => Err(format!(
                "truncated state: expected {n} more bytes at byte {} but only {} remain",
                self.at,
                self.b.len().saturating_sub(self.at)
            )),
        }
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().map_err(|_| "short")?,
        ))
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().map_err(|_| "short")?,
        ))
    }
    fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn f64s(&mut self) -> Result<Vec<f64>, String> {
        let n = self.u64()?;
        let bytes = n
            .checked_mul(8)
            .filter(|&b| b <= (self.b.len() - self.at) as u64)
            .ok_or_else(|| {
                format!(
                    "truncated state: a list of {n} values does not fit in the {} remaining bytes",
                    self.b.len() - self.at
                )
            })?;
        let raw = self.take(bytes as usize)?;
        Ok(raw
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snap() -> Snapshot {
        Snapshot {
            state: State::StepComplete,
            terminated: false,
            time: 0.25,
            start_time: 0.0,
            stop_time: Some(2.0),
            last_successful_time: 0.25,
            values: vec![1.0, -2.5, f64::MIN_POSITIVE],
            plant: vec![3.0, 4.0],
        }
    }

    #[test]
    fn serialised_state_round_trips_bit_exactly() {
        let mut out = Vec::new();
        snap().serialize("{g}", &mut out);
        assert_eq!(out.len(), snap().serialized_size("{g}"));
        assert_eq!(Snapshot::deserialize(&out, "{g}", 3).unwrap(), snap());
    }

    #[test]
    fn every_truncation_and_every_flipped_byte_is_rejected() {
        let mut out = Vec::new();
        snap().serialize("{g}", &mut out);
        for n in 0..out.len() {
            assert!(
                Snapshot::deserialize(&out[..n], "{g}", 3).is_err(),
                "len {n}"
            );
        }
        for i in 0..out.len() {
            let mut bad = out.clone();
            bad[i] ^= 0x40;
            assert!(Snapshot::deserialize(&bad, "{g}", 3).is_err(), "byte {i}");
        }
    }

    #[test]
    fn state_of_another_model_is_rejected_by_guid() {
        let mut out = Vec::new();
        snap().serialize("{a}", &mut out);
        let e = Snapshot::deserialize(&out, "{b}", 3).unwrap_err();
        assert!(e.contains("GUID {a}") && e.contains("{b}"), "{e}");
        let e = Snapshot::deserialize(&out, "{a}", 4).unwrap_err();
        assert!(e.contains("expected 4 values"), "{e}");
    }
}
