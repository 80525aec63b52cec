//! Parsing of can-utils `candump` log lines, both the `candump -L` log format
//! `(1700000000.123456) can0 401#FFF7004E80007FFF` and the default screen format
//! `can0  401   [8]  FF F7 00 4E 80 00 7F FF` (optionally preceded by a `-t` timestamp).

use rmp_can::RawFrame;

/// One parsed candump line.
#[derive(Debug, Clone, PartialEq)]
pub struct CandumpRecord<'a> {
    /// Timestamp in seconds, when the line has one.
    pub time_s: Option<f64>,
    /// Interface name (`can0`).
    pub iface: &'a str,
    /// The frame, or why it cannot be an RMP frame.
    pub frame: Result<RawFrame, Unsupported>,
}

/// A well-formed candump frame that no RMP decoder can take (extended id, remote, CAN FD).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unsupported {
    /// The CAN id as logged (29-bit for extended frames).
    pub id: u32,
    /// What kind of frame it is.
    pub reason: &'static str,
}

/// Why a line is not a candump line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CandumpError {
    /// The `(timestamp)` field is not a number.
    #[error("bad timestamp {0:?}")]
    Timestamp(String),
    /// The line ends before the named field.
    #[error("line ends before the {0}")]
    Missing(&'static str),
    /// The CAN id is not 3 (standard) or 8 (extended) hex digits.
    #[error("bad CAN id {0:?} (expected 3 or 8 hex digits)")]
    Id(String),
    /// The data is not hex byte pairs.
    #[error("bad data {0:?} (expected hex byte pairs)")]
    Data(String),
    /// More than 8 data bytes in a classic frame.
    #[error("{0} data bytes, a classic CAN frame carries at most 8")]
    TooLong(usize),
    /// The `[n]` length field is malformed or disagrees with the data.
    #[error("bad length field {0:?}")]
    Length(String),
    /// Characters after the frame that belong to neither format.
    #[error("unexpected text after the frame: {0:?}")]
    Trailing(String),
}

/// Parses one line; `Ok(None)` for blank lines and `#` comments.
pub fn parse_line(line: &str) -> Result<Option<CandumpRecord<'_>>, CandumpError> {
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') {
        return Ok(None);
    }
    let mut tokens = line.split_ascii_whitespace().peekable();
    let mut time_s = None;
    if let Some(tok) = tokens.peek()
        && let Some(inner) = tok.strip_prefix('(')
    {
        let inner = inner
            .strip_suffix(')')
            .ok_or_else(|| CandumpError::Timestamp((*tok).to_string()))?;
        time_s = Some(
            inner
                .parse::<f64>()
                .ok()
                .filter(|t| t.is_finite())
                .ok_or_else(|| CandumpError::Timestamp(inner.to_string()))?,
        );
        tokens.next();
    }
    let iface = tokens.next().ok_or(CandumpError::Missing("interface"))?;
    let frame_tok = tokens.next().ok_or(CandumpError::Missing("frame"))?;
    let rest: Vec<&str> = tokens.collect();
    let frame = if let Some((id, data)) = frame_tok.split_once('#') {
        // `candump -L` / `cansend` syntax. Newer can-utils may append a direction flag (R/T).
        if let Some(extra) = rest.first()
            && !(rest.len() == 1 && matches!(*extra, "R" | "T"))
        {
            return Err(CandumpError::Trailing(rest.join(" ")));
        }
        compact(id, data)?
    } else {
        spaced(frame_tok, &rest)?
    };
    Ok(Some(CandumpRecord {
        time_s,
        iface,
        frame,
    }))
}

fn parse_id(id: &str) -> Result<(u32, bool), CandumpError> {
    let bad = || CandumpError::Id(id.to_string());
    if !id.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(bad());
    }
    let value = u32::from_str_radix(id, 16).map_err(|_| bad())?;
    match id.len() {
        3 if value <= 0x7FF => Ok((value, false)),
        8 if value <= 0x1FFF_FFFF => Ok((value, true)),
        _ => Err(bad()),
    }
}

fn hex_bytes(s: &str) -> Result<Vec<u8>, CandumpError> {
    let bad = || CandumpError::Data(s.to_string());
    if !s.len().is_multiple_of(2) || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(bad());
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).map_err(|_| bad()))
        .collect()
}

fn build(
    id: u32,
    extended: bool,
    data: &[u8],
    dlc: Option<u8>,
) -> Result<Result<RawFrame, Unsupported>, CandumpError> {
    if extended {
        return Ok(Err(Unsupported {
            id,
            reason: "extended (29-bit) id; the RMP uses 11-bit ids only",
        }));
    }
    if data.len() > 8 {
        return Err(CandumpError::TooLong(data.len()));
    }
    let mut buf = [0u8; 8];
    buf[..data.len()].copy_from_slice(data);
    let dlc = dlc.unwrap_or(data.len() as u8);
    // `id` ≤ 0x7FF and dlc ≤ 15 were checked, so this cannot fail; map it anyway.
    RawFrame::with_dlc(id as u16, dlc, buf)
        .map(Ok)
        .map_err(|e| CandumpError::Length(e.to_string()))
}

/// `401#FFF7004E80007FFF`, `401#R`, `401##1...` (FD), `401#0011223344556677_C` (DLC 12).
fn compact(id: &str, data: &str) -> Result<Result<RawFrame, Unsupported>, CandumpError> {
    let (id, extended) = parse_id(id)?;
    if data.starts_with('#') {
        return Ok(Err(Unsupported {
            id,
            reason: "CAN FD frame; the RMP uses classic frames",
        }));
    }
    if data.starts_with('R') || data.starts_with('r') {
        return Ok(Err(Unsupported {
            id,
            reason: "remote (RTR) frame; the RMP uses data frames only",
        }));
    }
    let (hex, dlc) = match data.split_once('_') {
        Some((hex, dlc)) => {
            let d = u8::from_str_radix(dlc, 16)
                .ok()
                .filter(|d| (9..=15).contains(d))
                .ok_or_else(|| CandumpError::Length(dlc.to_string()))?;
            (hex, Some(d))
        }
        None => (data, None),
    };
    let bytes = hex_bytes(hex)?;
    if dlc.is_some() && bytes.len() != 8 {
        return Err(CandumpError::Length(data.to_string()));
    }
    build(id, extended, &bytes, dlc)
}

/// `401   [8]  FF F7 00 4E 80 00 7F FF` (the id token was already taken).
fn spaced(id: &str, rest: &[&str]) -> Result<Result<RawFrame, Unsupported>, CandumpError> {
    let (id, extended) = parse_id(id)?;
    let len_tok = rest
        .first()
        .ok_or(CandumpError::Missing("length field [n]"))?;
    let len: u8 = len_tok
        .strip_prefix('[')
        .and_then(|s| s.strip_suffix(']'))
        .and_then(|s| s.parse().ok())
        .filter(|n| *n <= 15)
        .ok_or_else(|| CandumpError::Length((*len_tok).to_string()))?;
    let after = &rest[1..];
    if after.first() == Some(&"remote") {
        return Ok(Err(Unsupported {
            id,
            reason: "remote (RTR) frame; the RMP uses data frames only",
        }));
    }
    let n = usize::from(len.min(8));
    if after.len() < n {
        return Err(CandumpError::Missing("data bytes"));
    }
    let mut bytes = Vec::with_capacity(n);
    for tok in &after[..n] {
        if tok.len() != 2 {
            return Err(CandumpError::Data((*tok).to_string()));
        }
        bytes.extend(hex_bytes(tok)?);
    }
    // `candump -a` appends the payload as ASCII in quotes; anything else is an error.
    let trailing = &after[n..];
    if let Some(first) = trailing.first()
        && !first.starts_with('\'')
    {
        return Err(CandumpError::Trailing(trailing.join(" ")));
    }
    build(id, extended, &bytes, (len > 8).then_some(len))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(line: &str) -> RawFrame {
        parse_line(line).unwrap().unwrap().frame.unwrap()
    }

    #[test]
    fn both_formats_give_the_same_frame() {
        let a = parse_line("(1700000000.123456) can0 401#FFF7004E80007FFF")
            .unwrap()
            .unwrap();
        assert_eq!(a.time_s, Some(1_700_000_000.123_456));
        assert_eq!(a.iface, "can0");
        let b = parse_line("  can0  401   [8]  FF F7 00 4E 80 00 7F FF")
            .unwrap()
            .unwrap();
        assert_eq!(b.time_s, None);
        assert_eq!(a.frame, b.frame);
        assert_eq!(a.frame.unwrap().to_string(), "401#FFF7004E80007FFF");
        let c = parse_line(
            " (1700000000.123456)  vcan1  413   [8]  00 C9 00 53 00 00 00 00  '...S....'",
        )
        .unwrap()
        .unwrap();
        assert_eq!(c.iface, "vcan1");
        assert_eq!(c.frame.unwrap().to_string(), "413#00C9005300000000");
    }

    #[test]
    fn short_long_and_empty_frames() {
        assert_eq!(frame("can0 412#").data(), &[] as &[u8]);
        assert_eq!(frame("can0  412   [0]").dlc(), 0);
        let f = frame("can0 401#0011223344556677_C");
        assert_eq!((f.dlc(), f.data().len()), (12, 8));
        assert_eq!(f.to_string(), "401#0011223344556677_C");
    }

    #[test]
    fn unsupported_frames_keep_their_id() {
        let r = parse_line("can0 12345678#00").unwrap().unwrap();
        assert_eq!(r.frame.unwrap_err().id, 0x1234_5678);
        let r = parse_line("can0 401#R").unwrap().unwrap();
        assert!(r.frame.unwrap_err().reason.contains("remote"));
        let r = parse_line("can0  401   [8]  remote request")
            .unwrap()
            .unwrap();
        assert!(r.frame.is_err());
        let r = parse_line("can0 401##1001122").unwrap().unwrap();
        assert!(r.frame.unwrap_err().reason.contains("FD"));
    }

    #[test]
    fn malformed_lines_are_errors() {
        for bad in [
            "(17x) can0 401#00",
            "can0",
            "can0 40#00",
            "can0 0800#00",
            "can0 401#0",
            "can0 401#001122334455667788",
            "can0 401#00 junk",
            "can0  401   [8]  FF F7",
            "can0  401   [x]  FF",
            "can0  401   [2]  FF F7 zz",
        ] {
            assert!(parse_line(bad).is_err(), "{bad}");
        }
        assert_eq!(parse_line("   ").unwrap(), None);
        assert_eq!(parse_line("# comment").unwrap(), None);
    }
}
