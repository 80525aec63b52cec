"""The ROS 2 Jazzy message types rmp's ROS 2 bridge speaks, as Cyclone DDS IDL structs.

Named as ROS 2's rosidl names them on the wire (`<package>::msg::dds_::<Type>_`), with the fields
of the Jazzy `.msg` files in their order and with their IDL types: `float64` is an IDL double,
`byte` an octet, `T[N]` an array, `T[]` a sequence, `string` an unbounded string. A message with no
fields (std_srvs/Trigger's request) carries rosidl's `uint8 structure_needs_at_least_one_member`.

Cyclone DDS serialises these on its own (classic CDR, XCDR1, little endian, with the 4-byte
encapsulation header `00 01 00 00`): the independent other end of rmp's CDR code.

Services follow rmw_cyclonedds_cpp: a request travels on `rq/<service>Request` and a reply on
`rr/<service>Reply`, each prefixed by rmw_cyclonedds's request header — the client's 64-bit id and
a 64-bit sequence number (`cdds_request_header_t { uint64_t guid; int64_t seq; }`), which the
server copies into its reply; the DDS type name stays the ROS one (`std_srvs::srv::dds_::
Trigger_Request_`). `CddsTrigger_Request` and `CddsTrigger_Response` are those framed samples.
"""

import types
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
import cyclonedds.idl.types as t


def _f(cls):
    """A field defaulting to a fresh default-constructed `cls`."""
    return field(default_factory=cls)


def _zeros(n):
    return field(default_factory=lambda: [0.0] * n)


# builtin_interfaces


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


# std_msgs


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = _f(Time)
    frame_id: str = ""


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


# geometry_msgs


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0
    w: t.float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = _f(Point)
    orientation: Quaternion = _f(Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = _f(Header)
    pose: Pose = _f(Pose)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = _f(Pose)
    covariance: t.array[t.float64, 36] = _zeros(36)


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = _f(Vector3)
    angular: Vector3 = _f(Vector3)


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header = _f(Header)
    twist: Twist = _f(Twist)


@dataclass
class TruncatedTwist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    """Not a ROS type: a geometry_msgs/Twist cut to its first double (8 of its 48 bytes), as a
    sender with a broken serialiser puts it on the wire; rmp must count it as bad CDR."""

    x: t.float64 = 0.0


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = _f(Twist)
    covariance: t.array[t.float64, 36] = _zeros(36)


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3 = _f(Vector3)
    rotation: Quaternion = _f(Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header = _f(Header)
    child_frame_id: str = ""
    transform: Transform = _f(Transform)


# nav_msgs


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = _f(Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = _f(PoseWithCovariance)
    twist: TwistWithCovariance = _f(TwistWithCovariance)


# tf2_msgs


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: t.sequence[TransformStamped] = field(default_factory=list)


# sensor_msgs


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header = _f(Header)
    name: t.sequence[str] = field(default_factory=list)
    position: t.sequence[t.float64] = field(default_factory=list)
    velocity: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)


@dataclass
class Imu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
    header: Header = _f(Header)
    orientation: Quaternion = _f(Quaternion)
    orientation_covariance: t.array[t.float64, 9] = _zeros(9)
    angular_velocity: Vector3 = _f(Vector3)
    angular_velocity_covariance: t.array[t.float64, 9] = _zeros(9)
    linear_acceleration: Vector3 = _f(Vector3)
    linear_acceleration_covariance: t.array[t.float64, 9] = _zeros(9)


@dataclass
class BatteryState(IdlStruct, typename="sensor_msgs::msg::dds_::BatteryState_"):
    header: Header = _f(Header)
    voltage: t.float32 = 0.0
    temperature: t.float32 = 0.0
    current: t.float32 = 0.0
    charge: t.float32 = 0.0
    capacity: t.float32 = 0.0
    design_capacity: t.float32 = 0.0
    percentage: t.float32 = 0.0
    power_supply_status: t.uint8 = 0
    power_supply_health: t.uint8 = 0
    power_supply_technology: t.uint8 = 0
    present: bool = False
    cell_voltage: t.sequence[t.float32] = field(default_factory=list)
    cell_temperature: t.sequence[t.float32] = field(default_factory=list)
    location: str = ""
    serial_number: str = ""


# diagnostic_msgs


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: t.byte = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: t.sequence[KeyValue] = field(default_factory=list)


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header = _f(Header)
    status: t.sequence[DiagnosticStatus] = field(default_factory=list)


# std_srvs


@dataclass
class Trigger_Request(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Request_"):
    structure_needs_at_least_one_member: t.uint8 = 0


@dataclass
class Trigger_Response(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Response_"):
    success: bool = False
    message: str = ""


@dataclass
class CddsTrigger_Request(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Request_"):
    """A Trigger request as rmw_cyclonedds_cpp frames it (see the module documentation)."""

    client_guid: t.uint64 = 0
    sequence_number: t.int64 = 0
    structure_needs_at_least_one_member: t.uint8 = 0


@dataclass
class CddsTrigger_Response(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Response_"):
    """A Trigger reply as rmw_cyclonedds_cpp frames it (see the module documentation)."""

    client_guid: t.uint64 = 0
    sequence_number: t.int64 = 0
    success: bool = False
    message: str = ""


# rcl_interfaces (the parameter services and /parameter_events)


@dataclass
class ParameterValue(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterValue_"):
    type: t.uint8 = 0
    bool_value: bool = False
    integer_value: t.int64 = 0
    double_value: t.float64 = 0.0
    string_value: str = ""
    byte_array_value: t.sequence[t.uint8] = field(default_factory=list)
    bool_array_value: t.sequence[bool] = field(default_factory=list)
    integer_array_value: t.sequence[t.int64] = field(default_factory=list)
    double_array_value: t.sequence[t.float64] = field(default_factory=list)
    string_array_value: t.sequence[str] = field(default_factory=list)


@dataclass
class Parameter(IdlStruct, typename="rcl_interfaces::msg::dds_::Parameter_"):
    name: str = ""
    value: ParameterValue = _f(ParameterValue)


@dataclass
class ParameterEvent(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterEvent_"):
    stamp: Time = _f(Time)
    node: str = ""
    new_parameters: t.sequence[Parameter] = field(default_factory=list)
    changed_parameters: t.sequence[Parameter] = field(default_factory=list)
    deleted_parameters: t.sequence[Parameter] = field(default_factory=list)


@dataclass
class SetParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::SetParametersResult_"):
    successful: bool = False
    reason: str = ""


@dataclass
class FloatingPointRange(IdlStruct, typename="rcl_interfaces::msg::dds_::FloatingPointRange_"):
    from_value: t.float64 = 0.0
    to_value: t.float64 = 0.0
    step: t.float64 = 0.0


@dataclass
class IntegerRange(IdlStruct, typename="rcl_interfaces::msg::dds_::IntegerRange_"):
    from_value: t.int64 = 0
    to_value: t.int64 = 0
    step: t.uint64 = 0


@dataclass
class ParameterDescriptor(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterDescriptor_"):
    name: str = ""
    type: t.uint8 = 0
    description: str = ""
    additional_constraints: str = ""
    read_only: bool = False
    dynamic_typing: bool = False
    floating_point_range: t.sequence[FloatingPointRange, 1] = field(default_factory=list)
    integer_range: t.sequence[IntegerRange, 1] = field(default_factory=list)


@dataclass
class ListParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::ListParametersResult_"):
    names: t.sequence[str] = field(default_factory=list)
    prefixes: t.sequence[str] = field(default_factory=list)


def _cdds_service(ros_type, request_fields, response_fields):
    """The request and reply classes of rcl_interfaces/srv/`ros_type` as rmw_cyclonedds_cpp
    frames them (the 16-byte request header first, then the fields)."""
    def make(kind, fields):
        ns = {"__annotations__": {"client_guid": t.uint64, "sequence_number": t.int64}}
        ns["client_guid"] = 0
        ns["sequence_number"] = 0
        for name, ty, default in fields:
            ns["__annotations__"][name] = ty
            ns[name] = default
        name = f"Cdds{ros_type}_{kind}"
        cls = types.new_class(
            name, (IdlStruct,),
            {"typename": f"rcl_interfaces::srv::dds_::{ros_type}_{kind}_"},
            lambda body: body.update(ns),
        )
        return dataclass(cls)
    return make("Request", request_fields), make("Response", response_fields)


_seq = lambda: field(default_factory=list)  # noqa: E731
CddsListParameters = _cdds_service(
    "ListParameters",
    [("prefixes", t.sequence[str], _seq()), ("depth", t.uint64, 0)],
    [("result", ListParametersResult, _f(ListParametersResult))],
)
CddsGetParameters = _cdds_service(
    "GetParameters",
    [("names", t.sequence[str], _seq())],
    [("values", t.sequence[ParameterValue], _seq())],
)
CddsGetParameterTypes = _cdds_service(
    "GetParameterTypes",
    [("names", t.sequence[str], _seq())],
    [("types", t.sequence[t.uint8], _seq())],
)
CddsDescribeParameters = _cdds_service(
    "DescribeParameters",
    [("names", t.sequence[str], _seq())],
    [("descriptors", t.sequence[ParameterDescriptor], _seq())],
)
CddsSetParameters = _cdds_service(
    "SetParameters",
    [("parameters", t.sequence[Parameter], _seq())],
    [("results", t.sequence[SetParametersResult], _seq())],
)
CddsSetParametersAtomically = _cdds_service(
    "SetParametersAtomically",
    [("parameters", t.sequence[Parameter], _seq())],
    [("result", SetParametersResult, _f(SetParametersResult))],
)
# The parameter services by their name under the node (`rmp/<name>`).
PARAMETER_SERVICES = {
    "list_parameters": CddsListParameters,
    "get_parameters": CddsGetParameters,
    "get_parameter_types": CddsGetParameterTypes,
    "describe_parameters": CddsDescribeParameters,
    "set_parameters": CddsSetParameters,
    "set_parameters_atomically": CddsSetParametersAtomically,
}


# The types by ROS name (`package/Type`), as the peer's command line and commands name them.
BY_ROS_NAME = {
    "builtin_interfaces/Time": Time,
    "std_msgs/Header": Header,
    "std_msgs/String": String,
    "geometry_msgs/Vector3": Vector3,
    "geometry_msgs/Point": Point,
    "geometry_msgs/Quaternion": Quaternion,
    "geometry_msgs/Pose": Pose,
    "geometry_msgs/PoseStamped": PoseStamped,
    "geometry_msgs/PoseWithCovariance": PoseWithCovariance,
    "geometry_msgs/Twist": Twist,
    "geometry_msgs/TwistStamped": TwistStamped,
    "test/TruncatedTwist": TruncatedTwist,
    "geometry_msgs/TwistWithCovariance": TwistWithCovariance,
    "geometry_msgs/Transform": Transform,
    "geometry_msgs/TransformStamped": TransformStamped,
    "nav_msgs/Odometry": Odometry,
    "tf2_msgs/TFMessage": TFMessage,
    "sensor_msgs/JointState": JointState,
    "sensor_msgs/Imu": Imu,
    "sensor_msgs/BatteryState": BatteryState,
    "diagnostic_msgs/KeyValue": KeyValue,
    "diagnostic_msgs/DiagnosticStatus": DiagnosticStatus,
    "diagnostic_msgs/DiagnosticArray": DiagnosticArray,
    "std_srvs/Trigger_Request": Trigger_Request,
    "std_srvs/Trigger_Response": Trigger_Response,
    "rcl_interfaces/ParameterEvent": ParameterEvent,
}
