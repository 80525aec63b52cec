//! ROS 2 parameters of the node: `ros2 param list|get|set|describe /rmp`.
//!
//! The table ([`Params`]) is pure: every `[limits]`, `[ros2]` and `[controller.external]`
//! value as a parameter (`limits.max_v_m_s`, `ros2.motor_timeout_s`,
//! `controller.external.goal_tolerance_m`, …), read-only but for the safe subset:
//!
//! - `limits.max_v_m_s`, `limits.max_omega_rad_s`: lowered (or raised back) within
//!   `(0, configured]`; the loop's safety filter applies them and checks again.
//! - `ros2.motor_timeout_s`: the `external` controller's hold time of a `/cmd_vel`, within the
//!   config file's bound `(0, 60]` s (0, "the controller's", is not a run-time value).
//! - `ros2.invert_linear_vel_cmds`, `ros2.invert_angular_vel_cmds`: the bridge's own flags.
//!
//! [`Params::decide`] says whether a set is taken (and what it does: an [`Effect`]) or why not;
//! the caller (`ParamServices` in `node.rs`) answers `SetParametersResult`, queues the effect into the
//! loop's inbox and publishes `/parameter_events`. The services (`~/list_parameters`,
//! `~/get_parameters`, `~/get_parameter_types`, `~/describe_parameters`, `~/set_parameters`,
//! `~/set_parameters_atomically`) are served on the bridge thread with the configured service
//! mapping, as `~/stop`.

use rmp_runtime::bounds::Bound;
use ros2_client::dds::{Node, Publisher, Server};
use ros2_client::parameters::raw::{
    FloatingPointRange, IntegerRange, Parameter, ParameterDescriptor, ParameterEvent,
    ParameterType, ParameterValue, SetParametersResult,
};
use ros2_client::rcl_interfaces::{
    DescribeParametersRequest, DescribeParametersResponse, GetParameterTypesRequest,
    GetParameterTypesResponse, GetParametersRequest, GetParametersResponse, ListParametersRequest,
    ListParametersResponse, ListParametersResult, SetParametersAtomicallyResponse,
    SetParametersRequest, SetParametersResponse,
};
use ros2_client::{ServiceMapping, ServiceTypeName};

use super::Ros2Settings;

/// A parameter's value (the types rmp's settings have).
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `bool`.
    Bool(bool),
    /// `integer`.
    Integer(i64),
    /// `double`.
    Double(f64),
    /// `string`.
    Str(String),
    /// `string_array`.
    StrArray(Vec<String>),
}

impl Value {
    /// The `rcl_interfaces/ParameterType` code.
    pub fn type_code(&self) -> u8 {
        match self {
            Value::Bool(_) => ParameterType::BOOL,
            Value::Integer(_) => ParameterType::INTEGER,
            Value::Double(_) => ParameterType::DOUBLE,
            Value::Str(_) => ParameterType::STRING,
            Value::StrArray(_) => ParameterType::STRING_ARRAY,
        }
    }

    /// As `rcl_interfaces/ParameterValue`.
    pub fn to_raw(&self) -> ParameterValue {
        let mut v = not_set();
        v.ptype = self.type_code();
        match self {
            Value::Bool(b) => v.boolean_value = *b,
            Value::Integer(i) => v.int_value = *i,
            Value::Double(d) => v.double_value = *d,
            Value::Str(s) => v.string_value.clone_from(s),
            Value::StrArray(a) => v.string_array.clone_from(a),
        }
        v
    }
}

/// An empty `ParameterValue` (type `NOT_SET`: the answer for an unknown name).
fn not_set() -> ParameterValue {
    ParameterValue {
        ptype: ParameterType::NOT_SET,
        boolean_value: false,
        int_value: 0,
        double_value: 0.0,
        string_value: String::new(),
        byte_array: Vec::new(),
        bool_array: Vec::new(),
        int_array: Vec::new(),
        double_array: Vec::new(),
        string_array: Vec::new(),
    }
}

/// Who may set a parameter, and within what.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    /// Read-only (described `read_only = true`); the range, when the config file bounds it.
    ReadOnly(Option<(f64, f64)>),
    /// A number within `(lo, hi]` (`lo` excluded when `lo_open`).
    Range {
        /// Lower end.
        lo: f64,
        /// Whether `lo` is excluded.
        lo_open: bool,
        /// Upper end, included (for a limit: the configured one).
        hi: f64,
    },
    /// A flag.
    Flag,
}

/// What an accepted set does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Effect {
    /// The loop's safety filter's speed limits (both, the other one unchanged).
    SpeedLimits {
        /// m/s.
        max_v_m_s: f64,
        /// rad/s.
        max_omega_rad_s: f64,
    },
    /// The `external` controller's hold time, s.
    MotorTimeout(f64),
    /// The bridge's `/cmd_vel` linear.x inversion.
    InvertLinear(bool),
    /// The bridge's `/cmd_vel` angular.z inversion.
    InvertAngular(bool),
}

/// One parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Dotted name (`limits.max_v_m_s`).
    pub name: String,
    /// Its value now.
    pub value: Value,
    /// Read-only or settable.
    pub rule: Rule,
    /// What it is (the descriptor's description).
    pub description: String,
}

/// What the table needs from the run besides `[ros2]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ParamInfo {
    /// The safety filter's limits in force (`[limits]` or derived): max_v_m_s,
    /// max_omega_rad_s, max_accel_m_s2, max_yaw_accel_rad_s2.
    pub limits: [f64; 4],
    /// `[controller.external]`'s numbers (names under it, e.g. `motor_timeout_s`,
    /// `limits.max_v_m_s`) when the run's controller is `external`; None otherwise (then
    /// `ros2.motor_timeout_s` is read-only: no controller follows outside commands).
    pub external: Option<Vec<(String, f64)>>,
    /// The hold time in force, s (`ros2.motor_timeout_s`'s value when it is 0 in the file).
    pub command_timeout_s: f64,
}

/// The names of the four safety-filter limits, in [`ParamInfo::limits`]' order.
pub const LIMIT_NAMES: [&str; 4] = [
    "limits.max_v_m_s",
    "limits.max_omega_rad_s",
    "limits.max_accel_m_s2",
    "limits.max_yaw_accel_rad_s2",
];

/// The node's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    list: Vec<Param>,
}

fn bound_of(bounds: &[Bound], path: &str) -> Option<(f64, f64)> {
    bounds.iter().find(|b| b.path == path).map(|b| (b.lo, b.hi))
}

impl Params {
    /// The table of a run with these settings.
    pub fn new(s: &Ros2Settings, info: &ParamInfo) -> Self {
        let mut list = Vec::new();
        let mut push = |name: &str, value: Value, rule: Rule, description: &str| {
            list.push(Param {
                name: name.to_string(),
                value,
                rule,
                description: description.to_string(),
            });
        };
        let [v, w, a, ya] = info.limits;
        let speed = |hi| Rule::Range {
            lo: 0.0,
            lo_open: true,
            hi,
        };
        push(
            LIMIT_NAMES[0],
            Value::Double(v),
            speed(v),
            "largest |v| the safety filter lets through, m/s (may be lowered, never above the configured one)",
        );
        push(
            LIMIT_NAMES[1],
            Value::Double(w),
            speed(w),
            "largest |omega| the safety filter lets through, rad/s (may be lowered, never above the configured one)",
        );
        let ro = |r| Rule::ReadOnly(r);
        push(
            LIMIT_NAMES[2],
            Value::Double(a),
            ro(None),
            "largest |dv/dt|, m/s^2 (read-only: the supervisor's stop ramps are fitted to it at start)",
        );
        push(
            LIMIT_NAMES[3],
            Value::Double(ya),
            ro(None),
            "largest |domega/dt|, rad/s^2 (read-only: the supervisor's stop ramps are fitted to it at start)",
        );
        let b = |p: &str| bound_of(Ros2Settings::BOUNDS, p);
        let str_ro = |v: &str| Value::Str(v.to_string());
        push(
            "ros2.node_name",
            str_ro(&s.node_name),
            ro(None),
            "node name",
        );
        push(
            "ros2.namespace",
            str_ro(&s.ros_namespace()),
            ro(None),
            "node namespace",
        );
        push(
            "ros2.domain_id",
            Value::Integer(i64::from(s.domain_id)),
            ro(b("ros2.domain_id")),
            "DDS domain (-1: ROS_DOMAIN_ID)",
        );
        push(
            "ros2.odom_frame",
            str_ro(&s.odom_frame),
            ro(None),
            "odometry frame",
        );
        push(
            "ros2.base_frame",
            str_ro(&s.base_frame),
            ro(None),
            "robot frame",
        );
        push(
            "ros2.broadcast_tf",
            Value::Bool(s.broadcast_tf),
            ro(None),
            "publish odom -> base_frame on /tf",
        );
        let timeout = if s.motor_timeout_s > 0.0 {
            s.motor_timeout_s
        } else {
            info.command_timeout_s
        };
        let (lo, hi) = b("ros2.motor_timeout_s").unwrap_or((0.0, 60.0));
        // Settable only down from the configured hold: a longer one would hold a quiet
        // client's last command, and lock the others out, for longer than the operator chose.
        let hi = hi.min(timeout);
        push(
            "ros2.motor_timeout_s",
            Value::Double(timeout),
            if info.external.is_some() {
                Rule::Range {
                    lo,
                    lo_open: true,
                    hi,
                }
            } else {
                ro(Some((lo, hi)))
            },
            "how long a /cmd_vel is held before the ramp to zero, s (the external controller's; settable with --controller external)",
        );
        push(
            "ros2.cmd_vel_stamped",
            Value::Bool(s.cmd_vel_stamped),
            ro(None),
            "cmd_vel is geometry_msgs/TwistStamped",
        );
        push(
            "ros2.invert_linear_vel_cmds",
            Value::Bool(s.invert_linear_vel_cmds),
            Rule::Flag,
            "negate /cmd_vel linear.x",
        );
        push(
            "ros2.invert_angular_vel_cmds",
            Value::Bool(s.invert_angular_vel_cmds),
            Rule::Flag,
            "negate /cmd_vel angular.z",
        );
        let distro = format!("{:?}", s.distro).to_lowercase();
        push(
            "ros2.distro",
            Value::Str(distro),
            ro(None),
            "peers' ROS 2 distribution",
        );
        let mapping = format!("{:?}", s.service_mapping).to_lowercase();
        push(
            "ros2.service_mapping",
            Value::Str(mapping),
            ro(None),
            "service request-id mapping",
        );
        push(
            "ros2.only_networks",
            Value::StrArray(s.only_networks.clone()),
            ro(None),
            "local addresses DDS uses (empty: all)",
        );
        for (name, value) in [
            ("ros2.diagnostics_period_s", s.diagnostics_period_s),
            ("ros2.max_abs_velocity_m_s", s.max_abs_velocity_m_s),
            ("ros2.max_abs_turn_rate_rad_s", s.max_abs_turn_rate_rad_s),
            ("ros2.max_goal_distance_m", s.max_goal_distance_m),
            ("ros2.max_cmd_vel_per_s", s.max_cmd_vel_per_s),
            ("ros2.burst_cmd_vel", s.burst_cmd_vel),
            ("ros2.max_service_calls_per_s", s.max_service_calls_per_s),
            ("ros2.burst_service_calls", s.burst_service_calls),
        ] {
            push(
                name,
                Value::Double(value),
                ro(b(name)),
                "see [ros2] in the README",
            );
        }
        push(
            "ros2.tap_bytes",
            Value::Integer(i64::try_from(s.tap_bytes).unwrap_or(i64::MAX)),
            ro(b("ros2.tap_bytes")),
            "bytes of the ring from the loop to the bridge",
        );
        for (name, value) in info.external.iter().flatten() {
            push(
                &format!("controller.external.{name}"),
                Value::Double(*value),
                ro(None),
                "[controller.external] (read-only; the hold time in force is ros2.motor_timeout_s)",
            );
        }
        Self { list }
    }

    /// Every parameter, in a fixed order.
    pub fn all(&self) -> &[Param] {
        &self.list
    }

    /// The parameter called `name`.
    pub fn get(&self, name: &str) -> Option<&Param> {
        self.list.iter().find(|p| p.name == name)
    }

    fn double(&self, name: &str) -> f64 {
        match self.get(name).map(|p| &p.value) {
            Some(Value::Double(d)) => *d,
            _ => f64::NAN,
        }
    }

    /// Whether `value` may be set as `name`, and what it does; else the reason (the
    /// `SetParametersResult.reason`). Pure: nothing changes until [`Params::commit`].
    pub fn decide(&self, name: &str, value: &ParameterValue) -> Result<(Value, Effect), String> {
        let Some(p) = self.get(name) else {
            return Err(format!("parameter '{name}' is not declared"));
        };
        let (lo, lo_open, hi) = match p.rule {
            Rule::ReadOnly(_) => {
                return Err(format!(
                    "parameter '{name}' is read-only (set it in the configuration file)"
                ));
            }
            Rule::Flag => {
                if value.ptype != ParameterType::BOOL {
                    return Err(wrong_type(name, "bool", value.ptype));
                }
                let b = value.boolean_value;
                let effect = if name == "ros2.invert_linear_vel_cmds" {
                    Effect::InvertLinear(b)
                } else {
                    Effect::InvertAngular(b)
                };
                return Ok((Value::Bool(b), effect));
            }
            Rule::Range { lo, lo_open, hi } => (lo, lo_open, hi),
        };
        // An integer is taken as a double (`ros2 param set /rmp limits.max_v_m_s 1` sends one).
        let x = match value.ptype {
            ParameterType::DOUBLE => value.double_value,
            ParameterType::INTEGER => value.int_value as f64,
            other => return Err(wrong_type(name, "double", other)),
        };
        let low_ok = if lo_open { x > lo } else { x >= lo };
        if !(x.is_finite() && low_ok && x <= hi) {
            let open = if lo_open { "(" } else { "[" };
            let why = if name.starts_with("limits.") && x > hi {
                " (a limit may only be lowered: the configured one is the most)"
            } else {
                ""
            };
            return Err(format!(
                "{name} = {x} is out of range {open}{lo}, {hi}]{why}"
            ));
        }
        let effect = match name {
            "limits.max_v_m_s" => Effect::SpeedLimits {
                max_v_m_s: x,
                max_omega_rad_s: self.double(LIMIT_NAMES[1]),
            },
            "limits.max_omega_rad_s" => Effect::SpeedLimits {
                max_v_m_s: self.double(LIMIT_NAMES[0]),
                max_omega_rad_s: x,
            },
            _ => Effect::MotorTimeout(x),
        };
        Ok((Value::Double(x), effect))
    }

    /// Stores an accepted value.
    pub fn commit(&mut self, name: &str, value: Value) {
        if let Some(p) = self.list.iter_mut().find(|p| p.name == name) {
            p.value = value;
        }
    }

    /// `list_parameters`: the names under any of `prefixes` (all when empty), at most `depth`
    /// levels below the prefix (0: any), and their namespaces (rclcpp's answer).
    pub fn list(&self, prefixes: &[String], depth: u64) -> ListParametersResult {
        let mut names = Vec::new();
        let mut spaces: Vec<String> = Vec::new();
        for p in &self.list {
            let n = &p.name;
            let rest = if prefixes.is_empty() {
                Some(n.as_str())
            } else {
                prefixes.iter().find_map(|pre| {
                    if n == pre {
                        Some("")
                    } else {
                        n.strip_prefix(pre.as_str())
                            .and_then(|r| r.strip_prefix('.'))
                    }
                })
            };
            let Some(rest) = rest else { continue };
            let levels = rest.matches('.').count() as u64 + 1;
            if depth != 0 && levels > depth {
                continue;
            }
            names.push(n.clone());
            if let Some((space, _)) = n.rsplit_once('.')
                && !spaces.iter().any(|s| s == space)
            {
                spaces.push(space.to_string());
            }
        }
        ListParametersResult {
            names,
            prefixes: spaces,
        }
    }

    /// `describe_parameters`: the descriptor of each name (type `NOT_SET` for an unknown one).
    pub fn describe(&self, name: &str) -> ParameterDescriptor {
        let mut d = ParameterDescriptor {
            name: name.to_string(),
            r#type: ParameterType::NOT_SET,
            description: String::new(),
            additional_constraints: String::new(),
            read_only: true,
            dynamic_typing: false,
            floating_point_range: Vec::new(),
            integer_range: Vec::new(),
        };
        let Some(p) = self.get(name) else {
            return d;
        };
        d.r#type = p.value.type_code();
        d.description.clone_from(&p.description);
        let range = match p.rule {
            Rule::ReadOnly(r) => r,
            Rule::Flag => None,
            Rule::Range { lo, lo_open, hi } => {
                d.read_only = false;
                if lo_open {
                    d.additional_constraints = format!("> {lo} (the lower end is excluded)");
                }
                Some((lo, hi))
            }
        };
        if let Some((from_value, to_value)) = range {
            if let Value::Integer(_) = p.value {
                d.integer_range.push(IntegerRange {
                    from_value: from_value as i64,
                    to_value: to_value as i64,
                    step: 0,
                });
            } else {
                d.floating_point_range.push(FloatingPointRange {
                    from_value,
                    to_value,
                    step: 0.0,
                });
            }
        }
        d
    }
}

fn type_name(code: u8) -> &'static str {
    match code {
        ParameterType::BOOL => "bool",
        ParameterType::INTEGER => "integer",
        ParameterType::DOUBLE => "double",
        ParameterType::STRING => "string",
        ParameterType::BYTE_ARRAY => "byte_array",
        ParameterType::BOOL_ARRAY => "bool_array",
        ParameterType::INTEGER_ARRAY => "integer_array",
        ParameterType::DOUBLE_ARRAY => "double_array",
        ParameterType::STRING_ARRAY => "string_array",
        _ => "not set",
    }
}

fn wrong_type(name: &str, want: &str, got: u8) -> String {
    format!(
        "parameter '{name}' is of type {want}, setting it to {} is not allowed",
        type_name(got)
    )
}

/// The services' names under the node, and their `rcl_interfaces` service types.
pub const SERVICE_NAMES: [(&str, &str); 6] = [
    ("list_parameters", "ListParameters"),
    ("get_parameters", "GetParameters"),
    ("get_parameter_types", "GetParameterTypes"),
    ("describe_parameters", "DescribeParameters"),
    ("set_parameters", "SetParameters"),
    ("set_parameters_atomically", "SetParametersAtomically"),
];

/// The six parameter services and the `/parameter_events` writer.
pub(crate) struct ParamServices {
    list: Server<ListParametersRequest, ListParametersResponse>,
    get: Server<GetParametersRequest, GetParametersResponse>,
    get_types: Server<GetParameterTypesRequest, GetParameterTypesResponse>,
    describe: Server<DescribeParametersRequest, DescribeParametersResponse>,
    set: Server<SetParametersRequest, SetParametersResponse>,
    set_atomically: Server<SetParametersRequest, SetParametersAtomicallyResponse>,
    events: Publisher<ParameterEvent>,
    /// The node's fully qualified name (`/rmp`, `/robot1/rmp`): the events' `node`.
    node: String,
}

impl ParamServices {
    /// Creates the services on `node` with `mapping` (`name(service)`: the absolute service
    /// name) and the `/parameter_events` writer.
    pub(crate) fn create(
        node: &mut Node,
        mapping: ServiceMapping,
        name: &dyn Fn(&str) -> Result<ros2_client::Name, String>,
        qos: ros2_client::qos::QosProfile,
        fq_node: String,
    ) -> Result<Self, String> {
        macro_rules! server {
            ($i:expr) => {{
                let (svc, ty) = SERVICE_NAMES[$i];
                node.create_server(
                    mapping,
                    &name(svc)?,
                    &ServiceTypeName::new("rcl_interfaces", ty),
                    qos.clone(),
                    qos.clone(),
                )
                .map_err(|e| format!("service {svc}: {e}"))?
            }};
        }
        let list = server!(0);
        let get = server!(1);
        let get_types = server!(2);
        let describe = server!(3);
        let set = server!(4);
        let set_atomically = server!(5);
        let topic = node.create_topic(
            &ros2_client::Name::new("/", "parameter_events")
                .map_err(|e| format!("parameter_events: {e}"))?,
            ros2_client::MessageTypeName::new("rcl_interfaces", "ParameterEvent"),
            &parameter_events_qos(),
        );
        let topic = topic.map_err(|e| format!("topic parameter_events: {e}"))?;
        let events = node
            .create_publisher(&topic, None)
            .map_err(|e| format!("writer parameter_events: {e}"))?;
        Ok(Self {
            list,
            get,
            get_types,
            describe,
            set,
            set_atomically,
            events,
            node: fq_node,
        })
    }

    /// Registers the six servers with `reg`, tokens `first..first + 6`.
    pub(crate) fn register(
        &mut self,
        reg: &rustdds_mio::Registry,
        first: usize,
    ) -> std::io::Result<()> {
        use rustdds_mio::{Interest, Token};
        let r = Interest::READABLE;
        reg.register(&mut self.list, Token(first), r)?;
        reg.register(&mut self.get, Token(first + 1), r)?;
        reg.register(&mut self.get_types, Token(first + 2), r)?;
        reg.register(&mut self.describe, Token(first + 3), r)?;
        reg.register(&mut self.set, Token(first + 4), r)?;
        reg.register(&mut self.set_atomically, Token(first + 5), r)
    }

    /// Publishes every parameter as new (as rclcpp does when a node declares them).
    pub(crate) fn announce(&self, table: &Params, stamp_ns: u64) -> bool {
        let new: Vec<Parameter> = table
            .all()
            .iter()
            .map(|p| Parameter {
                name: p.name.clone(),
                value: p.value.to_raw(),
            })
            .collect();
        self.publish(new, Vec::new(), stamp_ns)
    }

    fn publish(&self, new: Vec<Parameter>, changed: Vec<Parameter>, stamp_ns: u64) -> bool {
        let ev = ParameterEvent {
            stamp: ros2_client::builtin_interfaces::Time::from_nanos(
                i64::try_from(stamp_ns).unwrap_or(i64::MAX),
            ),
            node: self.node.clone(),
            new_parameters: new,
            changed_parameters: changed,
            deleted_parameters: Vec::new(),
        };
        self.events.publish(ev).is_ok()
    }

    /// Answers every request waiting. `apply` carries an accepted effect out (queues it for
    /// the loop, sets the bridge's flags); its error refuses the set. Returns the number of
    /// DDS failures and of undecodable requests.
    pub(crate) fn serve(
        &mut self,
        table: &mut Params,
        apply: &mut dyn FnMut(&str, Effect) -> Result<(), String>,
        stamp_ns: &dyn Fn() -> u64,
    ) -> (u64, u64) {
        let (mut dds, mut bad) = (0, 0);
        let mut ok = |failed: bool| {
            if failed {
                dds += 1;
            }
        };
        macro_rules! each {
            ($server:expr, |$req:ident| $answer:expr) => {
                loop {
                    match $server.receive_request() {
                        Ok(Some((id, $req))) => {
                            let reply = $answer;
                            ok($server.send_response(id, reply).is_err());
                        }
                        Ok(None) => break,
                        Err(_) => {
                            bad += 1;
                            break;
                        }
                    }
                }
            };
        }
        each!(self.list, |req| ListParametersResponse {
            result: table.list(&req.prefixes, req.depth),
        });
        each!(self.get, |req| GetParametersResponse {
            values: req
                .names
                .iter()
                .map(|n| table.get(n).map_or_else(not_set, |p| p.value.to_raw()))
                .collect(),
        });
        each!(self.get_types, |req| GetParameterTypesResponse {
            values: req
                .names
                .iter()
                .map(|n| table
                    .get(n)
                    .map_or(ParameterType::NOT_SET, |p| p.value.type_code()))
                .collect(),
        });
        each!(self.describe, |req| DescribeParametersResponse {
            values: req.names.iter().map(|n| table.describe(n)).collect(),
        });
        let mut changed = Vec::new();
        each!(self.set, |req| {
            let results = req
                .parameter
                .iter()
                .map(|p| set_one(table, &p.name, &p.value, apply, &mut changed))
                .collect();
            SetParametersResponse { results }
        });
        each!(self.set_atomically, |req| {
            let result = set_atomically(table, &req.parameter, apply, &mut changed);
            SetParametersAtomicallyResponse { result }
        });
        if !changed.is_empty() && !self.publish(Vec::new(), changed, stamp_ns()) {
            dds += 1;
        }
        (dds, bad)
    }
}

/// One set: decided, applied, stored, noted for `/parameter_events`.
fn set_one(
    table: &mut Params,
    name: &str,
    value: &ParameterValue,
    apply: &mut dyn FnMut(&str, Effect) -> Result<(), String>,
    changed: &mut Vec<Parameter>,
) -> SetParametersResult {
    let verdict = table
        .decide(name, value)
        .and_then(|(v, effect)| apply(name, effect).map(|()| v));
    match verdict {
        Ok(v) => {
            changed.push(Parameter {
                name: name.to_string(),
                value: v.to_raw(),
            });
            table.commit(name, v);
            SetParametersResult {
                successful: true,
                reason: String::new(),
            }
        }
        Err(reason) => SetParametersResult {
            successful: false,
            reason,
        },
    }
}

/// All or none: every one decided first, then applied in order.
fn set_atomically(
    table: &mut Params,
    params: &[Parameter],
    apply: &mut dyn FnMut(&str, Effect) -> Result<(), String>,
    changed: &mut Vec<Parameter>,
) -> SetParametersResult {
    let mut trial = table.clone();
    for p in params {
        match trial.decide(&p.name, &p.value) {
            Ok((v, _)) => trial.commit(&p.name, v),
            Err(reason) => {
                return SetParametersResult {
                    successful: false,
                    reason,
                };
            }
        }
    }
    for p in params {
        let r = set_one(table, &p.name, &p.value, apply, changed);
        if !r.successful {
            return r;
        }
    }
    SetParametersResult {
        successful: true,
        reason: String::new(),
    }
}

/// `/parameter_events`' QoS (rclcpp's `ParameterEventsQoS`: reliable, keep last 1000,
/// volatile — a transient-local writer would match it too).
fn parameter_events_qos() -> ros2_client::qos::QosProfile {
    use ros2_client::qos::{Durability, History, QosProfile, WhenFull};
    QosProfile::subscription_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1000 })
        .reliability_reliable(WhenFull::Fail)
}

use ros2_client::dds::rustdds::mio1 as rustdds_mio;

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> ParamInfo {
        ParamInfo {
            limits: [1.5, 1.2, 0.5, 7.0],
            external: Some(vec![("motor_timeout_s".into(), 0.5)]),
            command_timeout_s: 0.5,
        }
    }

    fn double(x: f64) -> ParameterValue {
        Value::Double(x).to_raw()
    }

    #[test]
    fn a_limit_may_be_lowered_and_raised_back_but_never_above_the_configured_one() {
        let t = Params::new(&Ros2Settings::default(), &info());
        let (v, e) = t.decide("limits.max_v_m_s", &double(0.3)).unwrap();
        assert_eq!(v, Value::Double(0.3));
        assert_eq!(
            e,
            Effect::SpeedLimits {
                max_v_m_s: 0.3,
                max_omega_rad_s: 1.2
            }
        );
        assert!(t.decide("limits.max_v_m_s", &double(1.5)).is_ok());
        let why = t.decide("limits.max_v_m_s", &double(1.6)).unwrap_err();
        assert!(why.contains("only be lowered"), "{why}");
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(
                t.decide("limits.max_omega_rad_s", &double(bad)).is_err(),
                "{bad}"
            );
        }
        let mut int = not_set();
        int.ptype = ParameterType::INTEGER;
        int.int_value = 1;
        assert_eq!(
            t.decide("limits.max_omega_rad_s", &int).unwrap().1,
            Effect::SpeedLimits {
                max_v_m_s: 1.5,
                max_omega_rad_s: 1.0
            }
        );
    }

    #[test]
    fn read_only_unknown_and_wrong_types_are_refused_with_the_reason() {
        let t = Params::new(&Ros2Settings::default(), &info());
        let why = t.decide("limits.max_accel_m_s2", &double(0.1)).unwrap_err();
        assert!(why.contains("read-only"), "{why}");
        assert!(
            t.decide("ros2.node_name", &Value::Str("x".into()).to_raw())
                .is_err()
        );
        assert!(
            t.decide("controller.external.motor_timeout_s", &double(1.0))
                .is_err()
        );
        assert!(
            t.decide("nope", &double(1.0))
                .unwrap_err()
                .contains("not declared")
        );
        let why = t
            .decide("ros2.invert_linear_vel_cmds", &double(1.0))
            .unwrap_err();
        assert!(why.contains("type bool"), "{why}");
        let why = t
            .decide("limits.max_v_m_s", &Value::Bool(true).to_raw())
            .unwrap_err();
        assert!(why.contains("type double"), "{why}");
        assert_eq!(
            t.decide("ros2.invert_angular_vel_cmds", &Value::Bool(true).to_raw())
                .unwrap()
                .1,
            Effect::InvertAngular(true)
        );
    }

    #[test]
    fn motor_timeout_has_the_config_files_bound_and_needs_the_external_controller() {
        let t = Params::new(&Ros2Settings::default(), &info());
        assert_eq!(
            t.get("ros2.motor_timeout_s").unwrap().value,
            Value::Double(0.5)
        );
        assert_eq!(
            t.decide("ros2.motor_timeout_s", &double(0.3)).unwrap().1,
            Effect::MotorTimeout(0.3)
        );
        // Lowered only: never above the configured 0.5 s.
        assert!(t.decide("ros2.motor_timeout_s", &double(0.6)).is_err());
        assert!(t.decide("ros2.motor_timeout_s", &double(0.0)).is_err());
        assert!(t.decide("ros2.motor_timeout_s", &double(60.5)).is_err());
        let none = ParamInfo {
            external: None,
            ..info()
        };
        let t = Params::new(&Ros2Settings::default(), &none);
        assert!(t.decide("ros2.motor_timeout_s", &double(1.0)).is_err());
        assert!(t.describe("ros2.motor_timeout_s").read_only);
    }

    #[test]
    fn describe_and_list_as_rclcpp() {
        let t = Params::new(&Ros2Settings::default(), &info());
        let d = t.describe("limits.max_v_m_s");
        assert!(!d.read_only);
        assert_eq!(d.r#type, ParameterType::DOUBLE);
        assert_eq!(d.floating_point_range[0].to_value, 1.5);
        let d = t.describe("ros2.domain_id");
        assert!(d.read_only);
        assert_eq!(d.integer_range[0].to_value, 232);
        assert_eq!(t.describe("nope").r#type, ParameterType::NOT_SET);
        let all = t.list(&[], 0);
        assert_eq!(all.names.len(), t.all().len());
        assert!(all.prefixes.contains(&"controller.external".to_string()));
        let lim = t.list(&["limits".into()], 1);
        assert_eq!(lim.names, LIMIT_NAMES);
        assert_eq!(t.list(&["controller".into()], 1).names.len(), 0);
        assert_eq!(t.list(&["controller".into()], 2).names.len(), 1);
    }

    #[test]
    fn an_atomic_set_is_all_or_nothing() {
        let mut t = Params::new(&Ros2Settings::default(), &info());
        let mut applied = Vec::new();
        let mut apply = |n: &str, e| {
            applied.push((n.to_string(), e));
            Ok(())
        };
        let p = |n: &str, v: f64| Parameter {
            name: n.into(),
            value: double(v),
        };
        let mut changed = Vec::new();
        let bad = [p("limits.max_v_m_s", 0.3), p("limits.max_omega_rad_s", 9.0)];
        let r = set_atomically(&mut t, &bad, &mut apply, &mut changed);
        assert!(!r.successful && r.reason.contains("max_omega"), "{r:?}");
        assert!(changed.is_empty());
        let good = [p("limits.max_v_m_s", 0.3), p("limits.max_omega_rad_s", 0.9)];
        assert!(set_atomically(&mut t, &good, &mut apply, &mut changed).successful);
        assert_eq!(changed.len(), 2);
        assert_eq!(
            applied.last().unwrap().1,
            Effect::SpeedLimits {
                max_v_m_s: 0.3,
                max_omega_rad_s: 0.9
            }
        );
        assert_eq!(t.get("limits.max_v_m_s").unwrap().value, Value::Double(0.3));
    }
}
