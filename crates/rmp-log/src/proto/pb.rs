//! Protocol Buffers wire format, by hand: the few primitives the log's encoders and decoders
//! need (varints, fixed 64/32-bit values, length-delimited fields), writing into a reused
//! `Vec<u8>` and reading from a borrowed slice. Nothing here allocates beyond the caller's
//! buffer.
//!
//! Proto3 rules: a scalar field equal to its default (0, empty) is not written and reads back
//! as the default. A float is "default" only when its bits are all zero, so `-0.0` and NaN are
//! written and read back bit for bit.

/// Wire type of a varint field.
pub const VARINT: u8 = 0;
/// Wire type of a fixed 64-bit field (`double`, `fixed64`).
pub const I64: u8 = 1;
/// Wire type of a length-delimited field (strings, bytes, messages, packed repeated fields).
pub const LEN: u8 = 2;
/// Wire type of a fixed 32-bit field (`fixed32`, `float`).
pub const I32: u8 = 5;

/// Appends `v` as a base-128 varint.
#[inline]
pub fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Bytes of `v` as a varint.
#[inline]
pub fn varint_len(v: u64) -> usize {
    // 1 + floor(bits / 7), with 0 taking one byte.
    let bits = 64 - (v | 1).leading_zeros() as usize;
    bits.div_ceil(7)
}

/// Appends a field key.
#[inline]
pub fn key(out: &mut Vec<u8>, field: u32, wire_type: u8) {
    varint(out, (u64::from(field) << 3) | u64::from(wire_type));
}

/// A `double` field (skipped when its bits are zero, i.e. `+0.0`).
#[inline]
pub fn double(out: &mut Vec<u8>, field: u32, v: f64) {
    if v.to_bits() != 0 {
        key(out, field, I64);
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// A `uint64`/`uint32`/`int64` (non-negative) or enum field (skipped when 0).
#[inline]
pub fn uint(out: &mut Vec<u8>, field: u32, v: u64) {
    if v != 0 {
        key(out, field, VARINT);
        varint(out, v);
    }
}

/// An `int32` field (skipped when 0): negative values take ten bytes, as protobuf says.
#[inline]
pub fn int32(out: &mut Vec<u8>, field: u32, v: i32) {
    uint(out, field, i64::from(v) as u64);
}

/// A `sint64` field, zigzag-encoded (skipped when 0).
#[inline]
pub fn sint64(out: &mut Vec<u8>, field: u32, v: i64) {
    uint(out, field, ((v << 1) ^ (v >> 63)) as u64);
}

/// The value of a zigzag-encoded varint (`sint64`).
#[inline]
pub fn unzigzag(v: u64) -> i64 {
    ((v >> 1) as i64) ^ -((v & 1) as i64)
}

/// A `bool` field (skipped when false).
#[inline]
pub fn boolean(out: &mut Vec<u8>, field: u32, v: bool) {
    uint(out, field, u64::from(v));
}

/// A `fixed32` field (skipped when 0).
#[inline]
pub fn fixed32(out: &mut Vec<u8>, field: u32, v: u32) {
    if v != 0 {
        key(out, field, I32);
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// A `bytes` field (skipped when empty).
#[inline]
pub fn bytes(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    if !b.is_empty() {
        key(out, field, LEN);
        varint(out, b.len() as u64);
        out.extend_from_slice(b);
    }
}

/// A `string` field (skipped when empty).
#[inline]
pub fn string(out: &mut Vec<u8>, field: u32, s: &str) {
    bytes(out, field, s.as_bytes());
}

/// A `string` field made of parts (skipped when they are all empty), without joining them
/// first.
pub fn string_parts(out: &mut Vec<u8>, field: u32, parts: &[&str]) {
    let n: usize = parts.iter().map(|p| p.len()).sum();
    if n > 0 {
        key(out, field, LEN);
        varint(out, n as u64);
        for p in parts {
            out.extend_from_slice(p.as_bytes());
        }
    }
}

/// A packed `repeated double` field (skipped when empty).
pub fn packed_doubles(out: &mut Vec<u8>, field: u32, values: &[f64]) {
    if !values.is_empty() {
        key(out, field, LEN);
        varint(out, (values.len() * 8) as u64);
        for v in values {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
}

/// A nested message (always written, even when empty: a present sub-message is not the same
/// as an absent one). `body` appends the message's fields; the length is patched in after.
///
/// One byte is reserved for the length, which is all a message under 128 bytes needs (every
/// per-cycle message of the log); a longer body is moved up by the extra length bytes.
#[inline]
pub fn message(out: &mut Vec<u8>, field: u32, body: impl FnOnce(&mut Vec<u8>)) {
    key(out, field, LEN);
    let at = out.len();
    out.push(0);
    body(out);
    let n = out.len() - at - 1;
    if n < 0x80 {
        out[at] = n as u8;
        return;
    }
    let extra = varint_len(n as u64) - 1;
    out.splice(at..at + 1, core::iter::repeat_n(0u8, extra + 1));
    let mut v = n as u64;
    for b in &mut out[at..at + extra + 1] {
        *b = (v as u8 & 0x7f) | if v >= 0x80 { 0x80 } else { 0 };
        v >>= 7;
    }
}

/// A `google.protobuf.Timestamp` (or `Duration`) message of a time in ns since the start of the
/// run.
#[inline]
pub fn time(out: &mut Vec<u8>, field: u32, t_ns: u64) {
    message(out, field, |out| {
        uint(out, 1, t_ns / 1_000_000_000);
        uint(out, 2, t_ns % 1_000_000_000);
    });
}

/// One field read from a message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value<'a> {
    /// A varint (integers, bools, enums).
    Varint(u64),
    /// A fixed 64-bit value (`double`, `fixed64`).
    I64(u64),
    /// A length-delimited value (strings, bytes, messages, packed fields).
    Len(&'a [u8]),
    /// A fixed 32-bit value.
    I32(u32),
}

impl<'a> Value<'a> {
    /// The value as a `double` (a varint or 32-bit value is taken as its number).
    pub fn f64(&self) -> f64 {
        match *self {
            Value::I64(b) => f64::from_bits(b),
            Value::Varint(v) => v as f64,
            Value::I32(b) => f64::from(f32::from_bits(b)),
            Value::Len(_) => f64::NAN,
        }
    }

    /// The value as an unsigned integer (0 for a length-delimited value).
    pub fn u64(&self) -> u64 {
        match *self {
            Value::Varint(v) | Value::I64(v) => v,
            Value::I32(v) => u64::from(v),
            Value::Len(_) => 0,
        }
    }

    /// The bytes of a length-delimited value (empty otherwise).
    pub fn bytes(&self) -> &'a [u8] {
        match *self {
            Value::Len(b) => b,
            _ => &[],
        }
    }
}

/// Why a message does not decode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Malformed {
    /// Byte offset in the message where decoding failed.
    pub at: usize,
    /// What was wrong.
    pub what: &'static str,
}

impl core::fmt::Display for Malformed {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "malformed protobuf at byte {}: {}", self.at, self.what)
    }
}

impl std::error::Error for Malformed {}

/// The fields of one message, in wire order.
pub struct Fields<'a> {
    buf: &'a [u8],
    at: usize,
}

/// Iterates over the fields of `buf`.
pub fn fields(buf: &[u8]) -> Fields<'_> {
    Fields { buf, at: 0 }
}

impl Fields<'_> {
    fn read_varint(&mut self) -> Result<u64, Malformed> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let Some(&b) = self.buf.get(self.at) else {
                return Err(self.bad("varint runs past the end"));
            };
            self.at += 1;
            v |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Ok(v);
            }
        }
        Err(self.bad("varint longer than ten bytes"))
    }

    fn take(&mut self, n: usize) -> Result<&[u8], Malformed> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.buf.len());
        let Some(end) = end else {
            return Err(self.bad("field runs past the end"));
        };
        let b = &self.buf[self.at..end];
        self.at = end;
        Ok(b)
    }

    fn bad(&self, what: &'static str) -> Malformed {
        Malformed { at: self.at, what }
    }
}

impl<'a> Iterator for Fields<'a> {
    type Item = Result<(u32, Value<'a>), Malformed>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.at >= self.buf.len() {
            return None;
        }
        let item = (|| {
            let k = self.read_varint()?;
            let field = u32::try_from(k >> 3).map_err(|_| self.bad("field number too large"))?;
            if field == 0 {
                return Err(self.bad("field number 0"));
            }
            let buf: &'a [u8] = self.buf;
            let value = match (k & 7) as u8 {
                VARINT => Value::Varint(self.read_varint()?),
                I64 => {
                    let b = self.take(8)?;
                    Value::I64(u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
                }
                LEN => {
                    let n = usize::try_from(self.read_varint()?)
                        .map_err(|_| self.bad("length too large"))?;
                    let start = self.at;
                    self.take(n)?;
                    Value::Len(&buf[start..start + n])
                }
                I32 => {
                    let b = self.take(4)?;
                    Value::I32(u32::from_le_bytes(b.try_into().unwrap_or([0; 4])))
                }
                _ => return Err(self.bad("unsupported wire type (groups are not used)")),
            };
            Ok((field, value))
        })();
        if item.is_err() {
            // Stop after the first error: the rest of the buffer cannot be framed.
            self.at = self.buf.len();
        }
        Some(item)
    }
}

/// The doubles of a packed `repeated double` field (a trailing partial value is dropped).
pub fn unpack_doubles(b: &[u8]) -> impl Iterator<Item = f64> + '_ {
    b.chunks_exact(8)
        .map(|c| f64::from_bits(u64::from_le_bytes(c.try_into().unwrap_or([0; 8]))))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_match_the_protobuf_examples() {
        // From the protobuf encoding guide: 150 is 96 01; a key of field 1, varint, is 08.
        let mut out = Vec::new();
        uint(&mut out, 1, 150);
        assert_eq!(out, [0x08, 0x96, 0x01]);
        for v in [0, 1, 127, 128, 16_383, 16_384, u64::MAX] {
            let mut b = Vec::new();
            varint(&mut b, v);
            assert_eq!(b.len(), varint_len(v), "{v}");
            let buf = [&[0x08][..], &b].concat();
            let mut f = fields(&buf).collect::<Vec<_>>();
            assert_eq!(f.pop(), Some(Ok((1, Value::Varint(v)))));
        }
    }

    #[test]
    fn long_nested_messages_get_a_longer_length() {
        for n in [0usize, 1, 127, 128, 300, 20_000] {
            let mut out = vec![0xaa];
            message(&mut out, 7, |o| o.extend(core::iter::repeat_n(0x55, n)));
            let got: Vec<_> = fields(&out[1..]).collect();
            assert_eq!(got.len(), 1, "{n}");
            let Ok((7, Value::Len(b))) = got[0] else {
                panic!("{n}: {:?}", got[0]);
            };
            assert_eq!(b.len(), n);
            assert!(b.iter().all(|&x| x == 0x55));
        }
    }

    #[test]
    fn floats_keep_their_bits_and_only_plus_zero_is_left_out() {
        for v in [-0.0, f64::NAN, f64::INFINITY, 1e-310, -1.5] {
            let mut out = Vec::new();
            double(&mut out, 3, v);
            let (f, got) = fields(&out).next().expect("a field").expect("decodes");
            assert_eq!((f, got.f64().to_bits()), (3, v.to_bits()));
        }
        let mut out = Vec::new();
        double(&mut out, 3, 0.0);
        assert!(out.is_empty());
    }

    #[test]
    fn truncated_and_bad_input_is_an_error_not_a_panic() {
        let mut out = Vec::new();
        string(&mut out, 2, "hello");
        double(&mut out, 3, 1.0);
        // Cut anywhere but at the one field boundary (7 bytes: key, length, "hello").
        for cut in (1..out.len()).filter(|&c| c != 7) {
            let r: Result<Vec<_>, _> = fields(&out[..cut]).collect();
            assert!(r.is_err(), "cut at {cut}");
        }
        assert!(fields(&[0x03]).next().expect("item").is_err()); // group start
        assert!(fields(&[0x00, 0x00]).next().expect("item").is_err()); // field 0
        assert!(fields(&[0xff; 12]).next().expect("item").is_err());
    }
}
