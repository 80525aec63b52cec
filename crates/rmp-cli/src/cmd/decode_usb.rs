//! `rmp decode --usb FILE`: a raw byte capture of the RMP's USB link (what `cat /dev/ttyUSB0 >
//! FILE` or `socat` records) to the same JSON Lines as a candump log. The bytes are deframed as
//! the runtime does ([`rmp_can::Deframer`]); a capture has no timestamps (`"t": null`), and
//! `iface` names the frame's channel (`usb:AA`, `usb:BB`, `usb:host`).
//!
//! Bytes skipped and checksum errors are reported on stderr with the byte offset where they
//! ended; frames that are whole but not decodable print `{"id", "error"}`. With `--strict`, the
//! first of either is an error (exit status 1).

use std::io::{Read, Write};
use std::process::ExitCode;

use rmp_can::usb::FRAME_LEN;
use rmp_can::{Deframed, Deframer, Origin, Platform, Resync, UsbFrame};

use super::decode::{DecodeError, ErrorRecord, Record, decode_frame};

/// The `iface` of a frame: its channel.
fn channel_name(f: &UsbFrame) -> &'static str {
    match f.origin() {
        Ok(Origin::BoardA) => "usb:AA",
        Ok(Origin::BoardB) => "usb:BB",
        Ok(Origin::Host) => "usb:host",
        Err(_) => "usb:?",
    }
}

/// Decodes a raw USB byte stream to JSON Lines on `out`.
pub fn decode_usb_stream<R: Read, W: Write>(
    mut input: R,
    out: W,
    path: &str,
    platform: &Platform,
    strict: bool,
) -> Result<ExitCode, DecodeError> {
    let mut out = std::io::BufWriter::new(out);
    let mut deframer = Deframer::new();
    let mut buf = [0u8; 8192];
    loop {
        let n = match input.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(source) => {
                return Err(DecodeError::Read {
                    path: path.to_string(),
                    line: 0,
                    source,
                });
            }
        };
        let mut chunk = &buf[..n];
        while let Some(ev) = deframer.next_event(&mut chunk) {
            // bytes read so far: for a frame, the offset just past its last byte (a frame always
            // ends on a byte read, never on one searched again after a checksum error)
            let at = deframer.stats().bytes as usize;
            match ev {
                Deframed::Frame(f) => write_frame(&mut out, &f, at, path, platform, strict)?,
                Deframed::Resync(r) => report_resync(&r, at, path, strict)?,
            }
        }
    }
    let pending = deframer.pending_skipped() as usize + deframer.buffered();
    if pending > 0 {
        let msg = format!("{pending} bytes at the end are not a whole frame");
        if strict {
            out.flush().map_err(DecodeError::Write)?;
            return Err(bad(path, deframer.stats().bytes as usize, msg));
        }
        eprintln!("rmp decode: {path}: {msg}");
    }
    out.flush().map_err(DecodeError::Write)?;
    Ok(ExitCode::SUCCESS)
}

/// A decode error at byte offset `at` (reported in the `line` field as the offset).
fn bad(path: &str, at: usize, message: String) -> DecodeError {
    DecodeError::BadFrame {
        path: format!("{path} (byte offset)"),
        line: at,
        message,
    }
}

fn report_resync(r: &Resync, at: usize, path: &str, strict: bool) -> Result<(), DecodeError> {
    let msg = match r {
        Resync::Skipped { bytes } => format!("{bytes} bytes skipped to the next start of frame"),
        Resync::Checksum { received, computed } => format!(
            "checksum {received:#04x}, computed {computed:#04x}: slid one byte (frame started at byte {})",
            at.saturating_sub(FRAME_LEN)
        ),
    };
    if strict {
        return Err(bad(path, at, msg));
    }
    eprintln!("rmp decode: {path}: byte {at}: {msg}");
    Ok(())
}

fn write_frame<W: Write>(
    out: &mut W,
    f: &UsbFrame,
    at: usize,
    path: &str,
    platform: &Platform,
    strict: bool,
) -> Result<(), DecodeError> {
    let decoded = f
        .to_raw()
        .map_err(|e| (u32::from(f.channel()), e.to_string()))
        .and_then(|raw| decode_frame(&raw, platform).map_err(|e| (u32::from(raw.id()), e)));
    let written = match decoded {
        Ok((id, name, fields)) => serde_json::to_writer(
            &mut *out,
            &Record {
                t: None,
                iface: channel_name(f),
                id,
                name,
                fields,
            },
        ),
        Err((id, message)) => {
            let message = format!("byte {}: {message}", at - FRAME_LEN);
            if strict {
                out.flush().map_err(DecodeError::Write)?;
                return Err(bad(path, at - FRAME_LEN, message));
            }
            serde_json::to_writer(
                &mut *out,
                &ErrorRecord {
                    id,
                    error: &message,
                },
            )
        }
    };
    written.map_err(|e| DecodeError::Write(e.into()))?;
    writeln!(out).map_err(DecodeError::Write)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rmp_can::RawFrame;

    fn robot(id: u16, data: [u8; 8]) -> Vec<u8> {
        UsbFrame::from_robot(&RawFrame::new(id, &data).unwrap(), Origin::BoardA)
            .unwrap()
            .bytes()
            .to_vec()
    }

    fn run(bytes: &[u8], strict: bool) -> (Result<ExitCode, DecodeError>, String) {
        let mut out = Vec::new();
        let r = decode_usb_stream(bytes, &mut out, "cap.bin", &Platform::rmp100(), strict);
        (r, String::from_utf8(out).unwrap())
    }

    #[test]
    fn frames_decode_to_the_same_records_as_can() {
        let mut cap = robot(0x401, [0xFF, 0xF7, 0x00, 0x4E, 0x80, 0x00, 0x7F, 0xFF]);
        cap.extend_from_slice(&[0x00, 0x13]); // garbage
        cap.extend(
            UsbFrame::from_host(&RawFrame::new(0x413, &[0, 0xC9, 0, 0x53, 0, 0, 0, 0]).unwrap())
                .unwrap()
                .bytes(),
        );
        let (r, out) = run(&cap, false);
        assert!(r.is_ok());
        let lines: Vec<serde_json::Value> = out
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 2, "{out}");
        assert_eq!(lines[0]["id"], 0x401);
        assert_eq!(lines[0]["iface"], "usb:AA");
        assert!(lines[0]["t"].is_null());
        let pitch = lines[0]["pitch_rad"].as_f64().unwrap();
        assert!((pitch - (-9.0f64 / 7.8).to_radians()).abs() < 1e-9);
        assert_eq!(lines[1]["id"], 0x413);
        assert_eq!(lines[1]["iface"], "usb:host");
        // strict: the garbage is an error naming where it was found (the next frame's start
        // bytes, 18 + 2 + 2, confirm it)
        let (r, _) = run(&cap, true);
        let e = r.unwrap_err().to_string();
        assert!(
            e.contains("cap.bin") && e.contains(":22:") && e.contains("2 bytes skipped"),
            "{e}"
        );
    }

    #[test]
    fn an_unknown_id_is_an_error_record_and_a_torn_tail_is_reported() {
        let mut cap = robot(0x123, [0; 8]);
        cap.extend_from_slice(&robot(0x402, [0; 8])[..10]);
        let (r, out) = run(&cap, false);
        assert!(r.is_ok());
        let v: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
        assert_eq!(v["id"], 0x123);
        assert!(v["error"].as_str().unwrap().contains("byte 0"), "{v}");
        let (r, _) = run(&cap, true);
        assert!(r.is_err());
    }
}
