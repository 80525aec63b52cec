//! Hardware-in-the-loop tests over a real Linux vcan bus.
//!
//! Each test is a `rmp_tests::hil::case`: on a host with vcan it runs here; on a host without
//! CAN the first one boots a VM with every case inside and each reports the guest's verdict; with
//! neither, a visible skip (a failure under `RMP_HIL_REQUIRED=1`). See `tests/src/hil/mod.rs`.

use std::io;
use std::time::{Duration, Instant};

use rmp_tests::hil::{self, Ctx, can};
use socketcan::{CanFrame, EmbeddedFrame, Frame, Socket};

/// `CAN_ERR_BUSOFF` from linux/can/error.h: the controller went bus-off.
const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
/// `CAN_ERR_CRTL` from linux/can/error.h: controller problems (details in data[1]).
const CAN_ERR_CRTL: u32 = 0x0000_0004;

macro_rules! hil_test {
    ($(#[$meta:meta])* fn $name:ident($ctx:ident) $body:block) => {
        $(#[$meta])*
        #[test]
        fn $name() {
            hil::case(stringify!($name), |$ctx: &Ctx| $body)
        }
    };
}

fn expect_frame(sock: &socketcan::CanSocket, what: &str) -> CanFrame {
    match can::read_within(sock, Duration::from_secs(2)) {
        Ok(Some(f)) => f,
        Ok(None) => panic!("{what}: nothing received within 2 s"),
        Err(e) => panic!("{what}: read failed: {e}"),
    }
}

hil_test! {
    /// The kernel CAN stack the other cases stand on: raw sockets on the bus see each other's
    /// frames byte for byte, an error filter lets exactly the subscribed sockets see an injected
    /// bus-off error frame, short-DLC frames pass unchanged, and a sender that outruns the bus
    /// gets only ENOBUFS/EAGAIN (never another error), so the runtime's transmit path can count it.
    fn vcan_stack(ctx) {
        let bus = ctx.bus();
        let tx = can::open(bus, false).expect("open tx socket");
        let errs = can::open(bus, true).expect("open error-subscribed socket");
        let plain = can::open(bus, false).expect("open plain socket");

        // 1. Data frames cross the bus unchanged.
        let payload = [1, 2, 3, 4, 5, 6, 7, 8];
        tx.write_frame(&can::data_frame(0x123, &payload)).expect("write 0x123");
        for (sock, who) in [(&errs, "error-subscribed"), (&plain, "plain")] {
            let f = expect_frame(sock, who);
            assert_eq!(f.raw_id() & 0x7FF, 0x123, "{who}: id");
            assert_eq!(f.data(), payload, "{who}: payload");
        }

        // 2. An injected bus-off error frame reaches only the socket with an error filter.
        let err = can::error_frame(CAN_ERR_BUSOFF | CAN_ERR_CRTL, &[0; 8]);
        tx.write_frame(&err).expect("write error frame");
        tx.write_frame(&can::data_frame(0x124, &[0xAA])).expect("write 0x124");
        match expect_frame(&errs, "error-subscribed, error frame") {
            CanFrame::Error(e) => {
                assert!(e.error_bits() & CAN_ERR_BUSOFF != 0, "bus-off bit: {:#x}", e.error_bits())
            }
            other => panic!("expected the error frame first, got {other:?}"),
        }
        let f = expect_frame(&errs, "error-subscribed, after error");
        assert_eq!(f.raw_id() & 0x7FF, 0x124);
        let f = expect_frame(&plain, "plain, error filtered out");
        assert!(!f.is_error_frame(), "plain socket received an error frame: {f:?}");
        assert_eq!(f.raw_id() & 0x7FF, 0x124, "plain socket: first frame after the error");

        // 3. A frame with a DLC too short for its id is carried as is (the runtime must reject it).
        tx.write_frame(&can::frame_with_dlc(0x400, 2, [9; 8])).expect("write short 0x400");
        let f = expect_frame(&plain, "short DLC");
        assert_eq!((f.raw_id() & 0x7FF, f.len()), (0x400, 2));

        // 4. Outrunning the bus: count what non-blocking writes return.
        drop(errs);
        drop(plain);
        let blaster = can::open(bus, false).expect("open blaster");
        blaster.set_nonblocking(true).expect("non-blocking");
        let frame = can::data_frame(0x7F0, &[0x55; 8]);
        let (mut ok, mut full, mut other) = (0u64, 0u64, Vec::new());
        let started = Instant::now();
        while started.elapsed() < Duration::from_millis(500) {
            match blaster.write_frame(&frame) {
                Ok(()) => ok += 1,
                Err(e) if e.raw_os_error() == Some(libc::ENOBUFS)
                    || e.kind() == io::ErrorKind::WouldBlock => full += 1,
                Err(e) => other.push(e.to_string()),
            }
        }
        let rate = ok as f64 / started.elapsed().as_secs_f64();
        ctx.metric("vcan_write_frames_per_s", format!("{rate:.0}"));
        ctx.metric("vcan_write_queue_full", full);
        assert!(other.is_empty(), "unexpected write errors: {:?}", &other[..other.len().min(5)]);
        assert!(ok > 1000, "only {ok} frames written in 0.5 s");

        // 5. After the burst the bus still carries frames to a fresh reader.
        let reader = can::open(bus, false).expect("open reader");
        std::thread::sleep(Duration::from_millis(20));
        tx.write_frame(&can::data_frame(0x125, &[7])).expect("write 0x125");
        let f = expect_frame(&reader, "after burst");
        assert_eq!(f.raw_id() & 0x7FF, 0x125);
    }
}
