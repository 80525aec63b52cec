//! What starting a new log part costs the writer thread, for callgrind.
//!
//! Writes a synthetic run (each 10 ms cycle: nine received frames, one sent, a status set) of
//! `SECONDS` (default 600) split every `PART_S` seconds (default 10), zstd chunks, no sync,
//! with run metadata of the size of a real one (~40 kB of config), and prints the writer's
//! stats. Count the instructions of the splits alone with
//!
//! ```text
//! cargo build --release -p rmp-log --example split_cost
//! valgrind --tool=callgrind --toggle-collect='*Encoder*next_part*' \
//!     target/release/examples/split_cost /tmp/split-cost 600 10
//! ```
//!
//! (the total over the run's parts - 1 splits), and `--toggle-collect='*Encoder*write_record*'`
//! for a cycle's cost next to it.

use std::path::PathBuf;
use std::time::Duration;

use rmp_log::{
    CanFrameRecord, LogCompression, LogOptions, LogRecord, LogSplit, LogWriter, RunMetadata,
    StatusRecord,
};

fn main() {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().unwrap_or_else(|| "/tmp/rmp-split-cost".into()));
    let seconds: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(600);
    let part_s: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(10);
    let _ = std::fs::remove_dir_all(&dir);
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("split_cost: {}: {e}", dir.display());
        std::process::exit(1);
    }
    let mut meta = RunMetadata::for_this_build();
    meta.config_toml = "# a setting and its comment\nkey = 1.0\n".repeat(1000);
    let options = LogOptions::new()
        .with_compression(LogCompression::Zstd)
        .with_sync_on_flush(false)
        .with_flush_interval(Duration::from_millis(500))
        .with_metadata(meta)
        .with_split(LogSplit {
            max_bytes: 0,
            max_duration_ns: part_s * 1_000_000_000,
        });
    let (mut tx, handle) = match LogWriter::create(dir.join("run.mcap"), options) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("split_cost: {e}");
            std::process::exit(1);
        }
    };
    for cycle in 0..seconds * 100 {
        let t_ns = cycle * 10_000_000;
        for id in 0x400u16..0x409 {
            let data = [cycle as u8, (cycle >> 8) as u8, id as u8, 1, 2, 3, 4, 5];
            tx.send_or_wait(LogRecord::CanRx(CanFrameRecord::new(
                cycle, t_ns, id, 8, &data,
            )));
        }
        tx.send_or_wait(LogRecord::CanTx(CanFrameRecord::new(
            cycle,
            t_ns,
            0x413,
            8,
            &[0, 0, 0, 0, 0, 0, 0, 0],
        )));
        let mut s = StatusRecord::zeroed(cycle, t_ns);
        s.pitch_rad = (cycle as f64 * 1e-3).sin() * 0.01;
        s.left_wheel_m = cycle as f64 * 1e-4;
        tx.send_or_wait(s);
    }
    drop(tx);
    match handle.finish() {
        Ok(s) => println!(
            "{} parts, {} records, {:.1} MB; longest split {:.3} ms; writer CPU {:.1} ms",
            s.parts,
            s.written,
            s.bytes as f64 / 1e6,
            s.split_ns_max as f64 / 1e6,
            s.writer_cpu_ns as f64 / 1e6
        ),
        Err(e) => {
            eprintln!("split_cost: {e}");
            std::process::exit(1);
        }
    }
}
