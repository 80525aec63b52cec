//! The ROS 2 bridge over real DDS, Rust side: RustDDS on both ends (the bridge and a
//! ros2-client peer node), inside a private network namespace this test creates — no DDS
//! packet leaves it (`unshare -n`, then `lo` up with multicast and a 224.0.0.0/4 route, the
//! only interface there is). The interop tests against Cyclone DDS are in `tests/tests/ros2.rs`.
//!
//! The test re-runs itself inside the namespace (`RMP_ROS2_NETNS_CHILD=1`); the child:
//!
//! 1. `contract`: the loop's records fed through a log sender's tap come out as `/odom`
//!    (frame ids, pose, covariance), `/tf` and `/diagnostics` (the supervisor state from the
//!    events) on the namespaced topics; `/cmd_vel` (negated by `invert_linear_vel_cmds`),
//!    `/goal_pose` and the `~/stop` service come out of the inbox as origin `ros2`, and the
//!    service answers; the participant restricted to `lo` (`only_networks`) works, an address
//!    the machine does not have is a start-up error.
//! 2. `control_thread_allocates_nothing`: the executor with the `external` controller, the
//!    bridge on its log sender and inbox, a peer subscribed to `/odom` and sending `/cmd_vel`
//!    at 100 Hz (discovered both ways before the run starts): no allocation on the control
//!    thread while armed (the simulator's calls excluded, as in `no_alloc.rs`), and the robot
//!    moved. Virtual time: the claim is about the loop's code path, and a real-time debug
//!    build on a loaded machine overruns into a safe stop.

mod alloc_counter;
mod executor_common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rmp_log::{
    CommandRecord, CommandSource, EventKind, EventLevel, EventRecord, LogSender, PoseRecord,
    StatusRecord, SupervisorState,
};
use rmp_ros2::msg::{diagnostic_msgs, geometry_msgs, nav_msgs, std_srvs, tf2_msgs};
use rmp_ros2::{BridgeInfo, Ros2Bridge, Ros2Settings};
use rmp_runtime::inbox::{Command, Inbox, Origin};
use ros2_client::qos::{Durability, History, QosProfile, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    ServiceMapping, ServiceTypeName, Subscription,
};

const CHILD_ENV: &str = "RMP_ROS2_NETNS_CHILD";

/// Runs this test again inside a new network namespace with only `lo` (multicast on).
fn in_private_netns(test: &str) {
    let exe = std::env::current_exe().expect("test binary");
    let script = "ip link set lo up && ip link set lo multicast on && \
                  ip route add 224.0.0.0/4 dev lo && exec \"$0\" \"$@\"";
    let out = std::process::Command::new("unshare")
        .args(["-n", "sh", "-c", script])
        .arg(&exe)
        .args(["--exact", test, "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, "1")
        .output()
        .expect("unshare (util-linux) must be installed to run the DDS tests");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    // The child's libtest summary tells a failed test from a namespace that could not be made.
    let ran = text.contains("running 1 test");
    assert!(
        out.status.success(),
        "{} ({}):\n{text}",
        if ran {
            "the test failed inside its private network namespace"
        } else {
            "no private network namespace: `unshare -n` needs root or CAP_SYS_ADMIN"
        },
        out.status
    );
    assert!(
        text.contains("test result: ok. 1 passed"),
        "the child did not run {test}:\n{text}"
    );
}

fn qos(reliable: bool, depth: usize) -> QosProfile {
    let q = QosProfile::subscription_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth });
    if reliable {
        q.reliability_reliable(WhenFull::Fail)
    } else {
        q.reliability_best_effort()
    }
}

/// A ros2-client node playing a stock ROS 2 node on `domain`.
struct Peer {
    node: Node,
    _context: Context,
}

impl Peer {
    fn new(domain: u16) -> Self {
        let context =
            Context::with_options(ContextOptions::new().domain_id(domain)).expect("peer context");
        let node = context
            .new_node(
                NodeName::new("/", "peer").unwrap(),
                NodeOptions::new().enable_rosout(false),
            )
            .expect("peer node");
        Self {
            node,
            _context: context,
        }
    }

    fn topic(
        &self,
        ns: &str,
        name: &str,
        pkg: &str,
        ty: &str,
        q: &QosProfile,
    ) -> ros2_client::dds::rustdds::Topic {
        self.node
            .create_topic(
                &Name::new(ns, name).unwrap(),
                MessageTypeName::new(pkg, ty),
                q,
            )
            .expect("topic")
    }

    fn sub<M: 'static>(
        &mut self,
        ns: &str,
        name: &str,
        pkg: &str,
        ty: &str,
        q: QosProfile,
    ) -> Subscription<M> {
        let t = self.topic(ns, name, pkg, ty, &q);
        self.node.create_subscription(&t, None).expect("reader")
    }

    fn publisher<M: serde::Serialize>(
        &mut self,
        ns: &str,
        name: &str,
        pkg: &str,
        ty: &str,
    ) -> Publisher<M> {
        let q = qos(true, 10);
        let t = self.topic(ns, name, pkg, ty, &q);
        self.node.create_publisher(&t, None).expect("writer")
    }
}

fn info() -> BridgeInfo {
    BridgeInfo {
        resolution: rmp_ros2::convert::Resolution::of(&rmp_can::Platform::rmp100()),
        wheel_radius_m: 0.2,
        hardware_id: "segway-rmp100 (test)".into(),
        command_timeout_s: 0.5,
        half_track_m: 0.234,
        robot_description: "<robot name=\"test\"/>".into(),
        parameters: rmp_ros2::ParamInfo::default(),
    }
}

fn twist(v: f64, w: f64) -> geometry_msgs::Twist {
    let mut t = geometry_msgs::Twist::default();
    t.linear.x = v;
    t.angular.z = w;
    t
}

#[test]
fn contract() {
    if std::env::var_os(CHILD_ENV).is_none() {
        return in_private_netns("contract");
    }
    let domain = 17;
    let settings = Ros2Settings {
        namespace: "/robot1".into(),
        invert_linear_vel_cmds: true,
        ..Ros2Settings::default()
    };
    let (inbox, tx) = Inbox::new(64);
    // An interface address the namespace does not have is a start-up error that names it.
    let elsewhere = Ros2Settings {
        only_networks: vec!["10.9.9.9".into()],
        ..settings.clone()
    };
    let e = Ros2Bridge::start(&elsewhere, domain, info(), tx.clone()).unwrap_err();
    assert!(e.to_string().contains("10.9.9.9 is not an address"), "{e}");
    let only_lo = Ros2Settings {
        only_networks: vec!["127.0.0.1".into()],
        ..settings
    };
    let (bridge, tap) = Ros2Bridge::start(&only_lo, domain, info(), tx).expect("bridge");
    bridge.mark_run_start();
    let mut log = LogSender::detached(tap);
    let mut peer = Peer::new(domain);
    let odom: Subscription<nav_msgs::Odometry> =
        peer.sub("/robot1", "odom", "nav_msgs", "Odometry", qos(false, 10));
    let tf: Subscription<tf2_msgs::TFMessage> =
        peer.sub("/robot1", "tf", "tf2_msgs", "TFMessage", qos(true, 100));
    let diag: Subscription<diagnostic_msgs::DiagnosticArray> = peer.sub(
        "/robot1",
        "diagnostics",
        "diagnostic_msgs",
        "DiagnosticArray",
        qos(true, 10),
    );
    // The root namespace's odom: nothing may arrive there.
    let stray: Subscription<nav_msgs::Odometry> =
        peer.sub("/", "odom", "nav_msgs", "Odometry", qos(false, 10));
    let cmd_vel: Publisher<geometry_msgs::Twist> =
        peer.publisher("/robot1", "cmd_vel", "geometry_msgs", "Twist");
    let goal: Publisher<geometry_msgs::PoseStamped> =
        peer.publisher("/robot1", "goal_pose", "geometry_msgs", "PoseStamped");
    let stop = peer
        .node
        .create_client::<std_srvs::TriggerRequest, std_srvs::TriggerResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/robot1/rmp", "stop").unwrap(),
            &ServiceTypeName::new("std_srvs", "Trigger"),
            qos(true, 10),
            qos(true, 10),
        )
        .expect("stop client");

    let started = Instant::now();
    let mut cycle = 0u64;
    let (mut got_odom, mut got_tf, mut got_running) = (None, None, false);
    let (mut velocity, mut goal_seen, mut stop_seen, mut stop_reply) = (None, false, false, None);
    let mut next_stop_request = 0u64;
    while started.elapsed() < Duration::from_secs(30)
        && !(got_odom.is_some()
            && got_tf.is_some()
            && got_running
            && velocity.is_some()
            && goal_seen
            && stop_seen
            && stop_reply.is_some())
    {
        cycle += 1;
        let t_ns = cycle * 10_000_000;
        if cycle == 2 {
            log.try_send(EventRecord::new(
                cycle,
                t_ns,
                EventLevel::Info,
                EventKind::Armed,
                "armed",
            ));
        }
        let mut s = StatusRecord::zeroed(cycle, t_ns);
        s.pitch_rad = 0.05;
        s.base_battery_v = 72.0;
        log.try_send(s);
        log.try_send(PoseRecord {
            cycle,
            t_ns,
            x_m: 1.5,
            y_m: -0.5,
            theta_rad: 0.25,
            pitch_rad: 0.05,
            pitch_rate_rad_s: 0.0,
            v_m_s: 0.125,
            omega_rad_s: -0.0625,
        });
        // The cycle's command carries the supervisor's state: armed from cycle 2.
        log.try_send(CommandRecord {
            cycle,
            t_ns,
            v_cmd_m_s: 0.0,
            omega_cmd_rad_s: 0.0,
            v_ctrl_m_s: f64::NAN,
            omega_ctrl_rad_s: f64::NAN,
            velocity_counts: 0,
            turn_counts: 0,
            config_id: 0,
            config_value: 0,
            source: CommandSource::Zero,
            supervisor: if cycle >= 2 {
                SupervisorState::Running
            } else {
                SupervisorState::Starting
            },
        });
        let _ = cmd_vel.publish(twist(0.4, 0.1));
        let mut g = geometry_msgs::PoseStamped::default();
        g.header.frame_id = "odom".into();
        g.pose.position.x = 1.0;
        let _ = goal.publish(g);
        // A request sent before the client's writer matched the service's reader is lost:
        // sent again every 20 cycles until one is answered (any answer will do).
        let due = stop_reply.is_none() && got_odom.is_some() && cycle >= next_stop_request;
        if due
            && stop
                .send_request(std_srvs::TriggerRequest::default())
                .is_ok()
        {
            next_stop_request = cycle + 20;
        }
        while let Ok(Some((o, _))) = odom.take() {
            got_odom = Some(o);
        }
        while let Ok(Some((t, _))) = tf.take() {
            got_tf = Some(t);
        }
        while let Ok(Some((d, _))) = diag.take() {
            got_running |= d.status[0].message == "running";
        }
        if let Ok(Some((_, r))) = stop.receive_response() {
            stop_reply = Some(r);
        }
        let d = inbox.drain();
        if let Some(m) = d.motion {
            assert_eq!(m.origin, Origin::Ros2);
            match m.command {
                Command::Velocity { .. } => velocity = Some(m.command),
                Command::Goal { x_m, .. } => {
                    assert_eq!(x_m, 1.0);
                    goal_seen = true;
                }
                other => panic!("{other:?}"),
            }
        }
        if let Some(o) = d.stop {
            assert_eq!(o, Origin::Ros2);
            stop_seen = true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let o = got_odom.expect("/robot1/odom reached the peer");
    assert_eq!(o.header.frame_id, "odom");
    assert_eq!(o.child_frame_id, "base_link");
    assert_eq!(
        (o.pose.pose.position.x, o.pose.pose.position.y),
        (1.5, -0.5)
    );
    assert_eq!(
        (o.twist.twist.linear.x, o.twist.twist.angular.z),
        (0.125, -0.0625)
    );
    assert!((o.twist.covariance[0] - 2.591e-7).abs() < 1e-10);
    // Stamped on the wall clock: within a minute of now.
    let now_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs() as i64;
    assert!(
        (i64::from(o.header.stamp.sec) - now_s).abs() < 60,
        "{:?}",
        o.header.stamp
    );
    let t = got_tf.expect("/robot1/tf");
    assert_eq!(t.transforms[0].child_frame_id, "base_link");
    assert!(
        got_running,
        "/robot1/diagnostics said running once the commands carried the running state"
    );
    assert_eq!(
        velocity,
        Some(Command::Velocity {
            v_m_s: -0.4,
            omega_rad_s: 0.1
        }),
        "inverted linear.x"
    );
    assert!(goal_seen && stop_seen);
    let r = stop_reply.expect("the stop service answered");
    assert!(r.success, "{r:?}");
    assert!(
        stray.take().ok().flatten().is_none(),
        "odom leaked outside the namespace"
    );
    let stats = bridge.stop();
    println!("bridge: {} over {cycle} cycles", stats.summary());
    // Each cycle fed one status (/joint_states, /imu) and one pose (/odom, /tf): all of them
    // were published, however quickly the loop above was satisfied.
    assert_eq!(stats.records_dropped, 0, "{stats:?}");
    assert!(stats.published >= 4 * cycle, "{cycle} cycles: {stats:?}");
    assert_eq!(stats.dds_errors, 0);
}

#[test]
fn control_thread_allocates_nothing() {
    if std::env::var_os(CHILD_ENV).is_none() {
        return in_private_netns("control_thread_allocates_nothing");
    }
    // The counter sees allocations on this thread (negative control).
    alloc_counter::reset();
    alloc_counter::set_counting(true);
    let v = std::hint::black_box(vec![1u8; 64]);
    alloc_counter::set_counting(false);
    drop(v);
    assert_eq!(alloc_counter::allocations(), 1);

    let domain = 23;
    let mut cfg = executor_common::config(5.0);
    cfg.run.controller = "external".into();
    let (inbox, tx) = Inbox::new(rmp_runtime::inbox::DEFAULT_INBOX_CAPACITY);
    let probe = tx.clone();
    let (bridge, tap) =
        Ros2Bridge::start(&Ros2Settings::default(), domain, info(), tx).expect("bridge");
    let sender = LogSender::detached(tap);
    // The peer: /odom read, /cmd_vel at 100 Hz, on its own thread.
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = Arc::clone(&stop);
    let peer = std::thread::spawn(move || {
        let mut p = Peer::new(domain);
        let odom: Subscription<nav_msgs::Odometry> =
            p.sub("/", "odom", "nav_msgs", "Odometry", qos(false, 10));
        let cmd: Publisher<geometry_msgs::Twist> =
            p.publisher("/", "cmd_vel", "geometry_msgs", "Twist");
        let (mut n, mut last_x) = (0u64, 0.0);
        while !stop2.load(Ordering::Relaxed) {
            let _ = cmd.publish(twist(0.3, 0.0));
            while let Ok(Some((o, _))) = odom.take() {
                n += 1;
                last_x = o.pose.pose.position.x;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        (n, last_x)
    });
    // /cmd_vel flows before the run starts.
    let t0 = Instant::now();
    while probe.sent() == 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no /cmd_vel from the peer"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let rig = executor_common::sim_rig(&cfg);
    let bus = alloc_counter::Uncounted {
        inner: rig,
        from_s: 1.5,
        to_s: 4.5,
        // 500 cycles in at least 1 s of wall time: the peer's /cmd_vel (every 10 ms of wall
        // time) reaches every 5th cycle, inside the 0.5 s (virtual) command hold, on any machine.
        pace: Duration::from_millis(2),
    };
    let (control, supervisor) = rmp_cli::cmd::run::build_control(&cfg).expect("control");
    let mut exec = rmp_runtime::executor::Executor::new(
        bus,
        rmp_runtime::clock::VirtualClock::new(),
        cfg.platform().unwrap(),
        control,
        supervisor,
        Some(sender),
        cfg.executor.clone(),
        rmp_runtime::executor::RunSignals::new(),
    );
    exec.attach_inbox(inbox);
    bridge.mark_run_start();
    alloc_counter::reset();
    let report = exec.run(Some(cfg.run.duration_s));
    alloc_counter::set_counting(false);
    let n = alloc_counter::allocations();
    // The bridge publishes what the run queued, then the peer takes the last of it.
    let stats = bridge.stop();
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, Ordering::Relaxed);
    let (odom_n, last_x) = peer.join().unwrap();
    println!(
        "allocations {n}; peer got {odom_n} /odom, last x {last_x:.3} m; bridge: {}",
        stats.summary()
    );
    assert!(
        report.armed_at_s.is_some_and(|t| t < 1.5),
        "{:?}",
        report.armed_at_s
    );
    assert!(
        report.first_safe_stop.is_none(),
        "{:?}",
        report.first_safe_stop
    );
    assert_eq!(
        n, 0,
        "allocations on the control thread with the ROS 2 bridge on"
    );
    // The peer drove it.
    assert!(last_x > 0.05, "x {last_x}");
    assert!(odom_n > 20, "{odom_n} /odom");
}
