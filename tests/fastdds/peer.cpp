// A stock ROS 2 node played by eProsima Fast DDS 2.9 (Debian's libfastrtps-dev), for rmp's
// interop tests (tests/tests/ros2_fastdds.rs): what an rclcpp node on rmw_fastrtps_cpp, ROS 2's
// default middleware, does on the wire, without any ROS installed.
//
// - Topics `rt/<name>` with ROS 2's DDS type names (`geometry_msgs::msg::dds_::Twist_`, ...) and
//   rclcpp's QoS (sensor data: best effort, volatile, keep last 5; default: reliable, volatile,
//   keep last 10). The types are hand-written TopicDataType classes serialised with Fast CDR
//   (classic CDR, the encapsulation header Fast CDR writes), fields in the Jazzy `.msg` order.
// - Services as rmw_fastrtps_cpp makes them (rmw_fastrtps_shared_cpp `__rmw_send_request`): the
//   request on `rq/<service>Request` written with WriteParams whose related sample identity
//   carries the client's reply-reader GUID; the request's id is the sample identity Fast DDS
//   gives the write (writer GUID, sequence number). rmw_fastrtps's service replaces that
//   writer GUID with the reader GUID when the request carries one (ServiceListener), so a
//   reply is this call's when its related sample identity has the request's sequence number
//   and either GUID (ClientListener::on_data_available: `writer_guid_ == ... || reader_guid_ ==
//   related_sample_identity.writer_guid()`; rcl then matches the sequence number). The reply
//   event says which GUID it named (`guid`: "reader" or "writer").
//
//   peer --domain N [--sub TOPIC=ROS_TYPE:QOS]... [--client SERVICE]...
//
// Output: one JSON object a line on stdout, the events of tests/ros2/peer.py (start, ready,
// sample, matched, published, reply, timeout, error; `t` is seconds of CLOCK_MONOTONIC).
// Commands on stdin, one a line, words separated by spaces:
//   pub TOPIC TYPE RATE_HZ DURATION_S LINEAR_X ANGULAR_Z [STAMP_AGE_S]
//       TYPE geometry_msgs/Twist or geometry_msgs/TwistStamped; a TwistStamped's stamp is the
//       system clock at each write minus STAMP_AGE_S ("zero": the stamp 0, as `ros2 topic pub`
//       leaves it). Once when RATE_HZ is 0; a new `pub` on the topic replaces the running one.
//   call SERVICE TIMEOUT_S      a std_srvs/Trigger call
//   quit

#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>
#include <fastcdr/exceptions/Exception.h>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/DataWriterListener.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/common/WriteParams.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

using namespace eprosima::fastdds::dds;
using eprosima::fastcdr::Cdr;
using eprosima::fastcdr::FastBuffer;
using eprosima::fastrtps::rtps::SampleIdentity;
using eprosima::fastrtps::rtps::SerializedPayload_t;
using eprosima::fastrtps::rtps::WriteParams;

// ---- output ------------------------------------------------------------------------------

static std::mutex out_mutex;

static double now_s() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
        .count();
}

/// A JSON string literal.
static std::string js(const std::string& s) {
    std::string o = "\"";
    for (unsigned char c : s) {
        if (c == '"' || c == '\\') {
            o += '\\';
            o += static_cast<char>(c);
        } else if (c < 0x20) {
            char b[8];
            std::snprintf(b, sizeof b, "\\u%04x", c);
            o += b;
        } else {
            o += static_cast<char>(c);
        }
    }
    return o + "\"";
}

/// A JSON number (NaN and infinities as null, as peer.py does).
static std::string jn(double v) {
    if (!std::isfinite(v)) return "null";
    char b[32];
    std::snprintf(b, sizeof b, "%.17g", v);
    return b;
}

static void emit(const std::string& json) {
    std::lock_guard<std::mutex> g(out_mutex);
    std::cout << json << "\n" << std::flush;
}

static void emit_error(const std::string& what) {
    emit("{\"ev\":\"error\",\"what\":" + js(what) + "}");
}

// ---- messages ----------------------------------------------------------------------------

struct Time {
    int32_t sec = 0;
    uint32_t nanosec = 0;
    void ser(Cdr& c) const { c << sec << nanosec; }
    void de(Cdr& c) { c >> sec >> nanosec; }
    std::string json() const {
        return "{\"sec\":" + std::to_string(sec) + ",\"nanosec\":" + std::to_string(nanosec) + "}";
    }
};

struct Header {
    Time stamp;
    std::string frame_id;
    void ser(Cdr& c) const {
        stamp.ser(c);
        c << frame_id;
    }
    void de(Cdr& c) {
        stamp.de(c);
        c >> frame_id;
    }
    std::string json() const {
        return "{\"stamp\":" + stamp.json() + ",\"frame_id\":" + js(frame_id) + "}";
    }
};

struct Vec3 {
    double x = 0, y = 0, z = 0;
    void ser(Cdr& c) const { c << x << y << z; }
    void de(Cdr& c) { c >> x >> y >> z; }
    std::string json() const {
        return "{\"x\":" + jn(x) + ",\"y\":" + jn(y) + ",\"z\":" + jn(z) + "}";
    }
};

struct Quat {
    double x = 0, y = 0, z = 0, w = 1;
    void de(Cdr& c) { c >> x >> y >> z >> w; }
    std::string json() const {
        return "{\"x\":" + jn(x) + ",\"y\":" + jn(y) + ",\"z\":" + jn(z) + ",\"w\":" + jn(w) + "}";
    }
};

static std::string cov_json(const double (&a)[36]) {
    std::string o = "[";
    for (int i = 0; i < 36; i++) o += (i ? "," : "") + jn(a[i]);
    return o + "]";
}

/// geometry_msgs/Twist.
struct Twist {
    Vec3 linear, angular;
    void ser(Cdr& c) const {
        linear.ser(c);
        angular.ser(c);
    }
    void de(Cdr& c) {
        linear.de(c);
        angular.de(c);
    }
    std::string json() const {
        return "{\"linear\":" + linear.json() + ",\"angular\":" + angular.json() + "}";
    }
};

/// geometry_msgs/TwistStamped.
struct TwistStamped {
    Header header;
    Twist twist;
    void ser(Cdr& c) const {
        header.ser(c);
        twist.ser(c);
    }
    void de(Cdr& c) {
        header.de(c);
        twist.de(c);
    }
    std::string json() const {
        return "{\"header\":" + header.json() + ",\"twist\":" + twist.json() + "}";
    }
};

/// nav_msgs/Odometry.
struct Odometry {
    Header header;
    std::string child_frame_id;
    Vec3 position;
    Quat orientation;
    double pose_cov[36] = {};
    Twist twist;
    double twist_cov[36] = {};
    void ser(Cdr&) const {}
    void de(Cdr& c) {
        header.de(c);
        c >> child_frame_id;
        position.de(c);
        orientation.de(c);
        for (double& v : pose_cov) c >> v;
        twist.de(c);
        for (double& v : twist_cov) c >> v;
    }
    std::string json() const {
        return "{\"header\":" + header.json() + ",\"child_frame_id\":" + js(child_frame_id) +
               ",\"pose\":{\"pose\":{\"position\":" + position.json() +
               ",\"orientation\":" + orientation.json() + "},\"covariance\":" +
               cov_json(pose_cov) + "},\"twist\":{\"twist\":" + twist.json() +
               ",\"covariance\":" + cov_json(twist_cov) + "}}";
    }
};

/// diagnostic_msgs/DiagnosticArray.
struct DiagnosticArray {
    struct KeyValue {
        std::string key, value;
    };
    struct Status {
        uint8_t level = 0;
        std::string name, message, hardware_id;
        std::vector<KeyValue> values;
    };
    Header header;
    std::vector<Status> status;
    void ser(Cdr&) const {}
    void de(Cdr& c) {
        header.de(c);
        uint32_t n = 0;
        c >> n;
        if (n > 10000) throw eprosima::fastcdr::exception::NotEnoughMemoryException("status");
        status.resize(n);
        for (Status& s : status) {
            c >> s.level >> s.name >> s.message >> s.hardware_id;
            uint32_t k = 0;
            c >> k;
            if (k > 10000) throw eprosima::fastcdr::exception::NotEnoughMemoryException("values");
            s.values.resize(k);
            for (KeyValue& kv : s.values) c >> kv.key >> kv.value;
        }
    }
    std::string json() const {
        std::string o = "{\"header\":" + header.json() + ",\"status\":[";
        for (size_t i = 0; i < status.size(); i++) {
            const Status& s = status[i];
            o += (i ? "," : "");
            o += "{\"level\":" + std::to_string(s.level) + ",\"name\":" + js(s.name) +
                 ",\"message\":" + js(s.message) + ",\"hardware_id\":" + js(s.hardware_id) +
                 ",\"values\":[";
            for (size_t j = 0; j < s.values.size(); j++) {
                o += (j ? "," : "");
                o += "{\"key\":" + js(s.values[j].key) + ",\"value\":" + js(s.values[j].value) +
                     "}";
            }
            o += "]}";
        }
        return o + "]}";
    }
};

/// std_srvs/Trigger's request (rosidl's placeholder member of an empty message).
struct TriggerRequest {
    uint8_t structure_needs_at_least_one_member = 0;
    void ser(Cdr& c) const { c << structure_needs_at_least_one_member; }
    void de(Cdr& c) { c >> structure_needs_at_least_one_member; }
};

/// std_srvs/Trigger's response.
struct TriggerResponse {
    bool success = false;
    std::string message;
    void ser(Cdr& c) const { c << success << message; }
    void de(Cdr& c) { c >> success >> message; }
    std::string json() const {
        return std::string("{\"success\":") + (success ? "true" : "false") +
               ",\"message\":" + js(message) + "}";
    }
};

/// A ROS message type `T` for Fast DDS, by its DDS type name; classic CDR through Fast CDR.
template <class T>
class RosType : public TopicDataType {
  public:
    explicit RosType(const std::string& dds_name) {
        setName(dds_name.c_str());
        m_typeSize = 65536 + 4;
        m_isGetKeyDefined = false;
    }
    bool serialize(void* data, SerializedPayload_t* payload) override {
        FastBuffer buf(reinterpret_cast<char*>(payload->data), payload->max_size);
        Cdr c(buf, Cdr::DEFAULT_ENDIAN, Cdr::DDS_CDR);
        payload->encapsulation = c.endianness() == Cdr::BIG_ENDIANNESS ? CDR_BE : CDR_LE;
        try {
            c.serialize_encapsulation();
            static_cast<T*>(data)->ser(c);
        } catch (eprosima::fastcdr::exception::Exception&) {
            return false;
        }
        payload->length = static_cast<uint32_t>(c.getSerializedDataLength());
        return true;
    }
    bool deserialize(SerializedPayload_t* payload, void* data) override {
        FastBuffer buf(reinterpret_cast<char*>(payload->data), payload->length);
        Cdr c(buf, Cdr::DEFAULT_ENDIAN, Cdr::DDS_CDR);
        try {
            c.read_encapsulation();
            payload->encapsulation = c.endianness() == Cdr::BIG_ENDIANNESS ? CDR_BE : CDR_LE;
            static_cast<T*>(data)->de(c);
        } catch (eprosima::fastcdr::exception::Exception& e) {
            emit_error(std::string("cannot decode a ") + getName() + ": " + e.what());
            return false;
        }
        return true;
    }
    std::function<uint32_t()> getSerializedSizeProvider(void*) override {
        return [] { return static_cast<uint32_t>(65536 + 4); };
    }
    void* createData() override { return new T(); }
    void deleteData(void* data) override { delete static_cast<T*>(data); }
    bool getKey(void*, eprosima::fastrtps::rtps::InstanceHandle_t*, bool) override {
        return false;
    }
};

// ---- QoS ---------------------------------------------------------------------------------

/// rclcpp's profiles: `sensor` (SensorDataQoS: best effort, keep last 5), `reliable` (the
/// default: reliable, keep last 10); volatile both. rmw_fastrtps's memory policy.
static void apply_qos(const std::string& kind, ReliabilityQosPolicy& rel, HistoryQosPolicy& hist,
                      DurabilityQosPolicy& dur) {
    dur.kind = VOLATILE_DURABILITY_QOS;
    hist.kind = KEEP_LAST_HISTORY_QOS;
    if (kind == "sensor") {
        rel.kind = BEST_EFFORT_RELIABILITY_QOS;
        hist.depth = 5;
    } else {
        rel.kind = RELIABLE_RELIABILITY_QOS;
        hist.depth = kind == "tf" ? 100 : 10;
    }
}

static DataReaderQos reader_qos(const std::string& kind) {
    DataReaderQos q = DATAREADER_QOS_DEFAULT;
    apply_qos(kind, q.reliability(), q.history(), q.durability());
    q.endpoint().history_memory_policy =
        eprosima::fastrtps::rtps::PREALLOCATED_WITH_REALLOC_MEMORY_MODE;
    return q;
}

static DataWriterQos writer_qos(const std::string& kind) {
    DataWriterQos q = DATAWRITER_QOS_DEFAULT;
    apply_qos(kind, q.reliability(), q.history(), q.durability());
    q.endpoint().history_memory_policy =
        eprosima::fastrtps::rtps::PREALLOCATED_WITH_REALLOC_MEMORY_MODE;
    return q;
}

// ---- the node ----------------------------------------------------------------------------

/// Reports a reader's or writer's match count changes.
struct MatchListener : public DataReaderListener, public DataWriterListener {
    std::string topic;
    std::function<void(DataReader*)> on_data;
    void on_subscription_matched(DataReader*, const SubscriptionMatchedStatus& s) override {
        emit("{\"ev\":\"matched\",\"topic\":" + js(topic) + ",\"t\":" + jn(now_s()) +
             ",\"count\":" + std::to_string(s.current_count) + "}");
    }
    void on_publication_matched(DataWriter*, const PublicationMatchedStatus& s) override {
        emit("{\"ev\":\"matched\",\"topic\":" + js(topic) + ",\"t\":" + jn(now_s()) +
             ",\"count\":" + std::to_string(s.current_count) + "}");
    }
    void on_data_available(DataReader* r) override {
        if (on_data) on_data(r);
    }
};

/// Takes every sample of `r` as `T`, emitting each with data.
template <class T>
static void take_all(DataReader* r, const std::string& topic) {
    T msg;
    SampleInfo info;
    while (r->take_next_sample(&msg, &info) == ReturnCode_t::RETCODE_OK) {
        if (info.valid_data) {
            emit("{\"ev\":\"sample\",\"topic\":" + js(topic) + ",\"t\":" + jn(now_s()) +
                 ",\"msg\":" + msg.json() + "}");
        }
    }
}

struct Client {
    Topic* req_topic = nullptr;
    Topic* rep_topic = nullptr;
    DataWriter* writer = nullptr;
    DataReader* reader = nullptr;
    std::unique_ptr<MatchListener> wl, rl;
    std::mutex call_mutex;
};

struct Publishing {
    std::atomic<bool> stop{false};
    std::thread thread;
};

class Node {
  public:
    explicit Node(int domain) {
        DomainParticipantQos pq = PARTICIPANT_QOS_DEFAULT;
        pq.name("fastdds_peer");
        participant_ = DomainParticipantFactory::get_instance()->create_participant(domain, pq);
        if (!participant_) throw std::runtime_error("cannot create the participant");
        publisher_ = participant_->create_publisher(PUBLISHER_QOS_DEFAULT);
        subscriber_ = participant_->create_subscriber(SUBSCRIBER_QOS_DEFAULT);
        if (!publisher_ || !subscriber_) throw std::runtime_error("cannot create pub/sub");
        reg<Twist>("geometry_msgs::msg::dds_::Twist_");
        reg<TwistStamped>("geometry_msgs::msg::dds_::TwistStamped_");
        reg<Odometry>("nav_msgs::msg::dds_::Odometry_");
        reg<DiagnosticArray>("diagnostic_msgs::msg::dds_::DiagnosticArray_");
        reg<TriggerRequest>("std_srvs::srv::dds_::Trigger_Request_");
        reg<TriggerResponse>("std_srvs::srv::dds_::Trigger_Response_");
    }

    /// `TOPIC=ROS_TYPE:QOS`.
    void subscribe(const std::string& spec) {
        auto eq = spec.find('=');
        auto colon = spec.find(':', eq);
        if (eq == std::string::npos) throw std::runtime_error("--sub " + spec + ": no '='");
        std::string topic = spec.substr(0, eq);
        std::string ros_type = spec.substr(eq + 1, colon == std::string::npos ? std::string::npos
                                                                               : colon - eq - 1);
        std::string kind = colon == std::string::npos ? "sensor" : spec.substr(colon + 1);
        auto l = std::make_unique<MatchListener>();
        l->topic = topic;
        std::string dds;
        if (ros_type == "nav_msgs/Odometry") {
            dds = "nav_msgs::msg::dds_::Odometry_";
            l->on_data = [topic](DataReader* r) { take_all<Odometry>(r, topic); };
        } else if (ros_type == "diagnostic_msgs/DiagnosticArray") {
            dds = "diagnostic_msgs::msg::dds_::DiagnosticArray_";
            l->on_data = [topic](DataReader* r) { take_all<DiagnosticArray>(r, topic); };
        } else {
            throw std::runtime_error("--sub: type " + ros_type + " not known to this peer");
        }
        Topic* t = topic_of(topic, dds);
        // A deeper reader history than SensorDataQoS's 5, as peer.py keeps (the history is
        // the reader's own; a stalled listener on this loaded machine must not drop samples).
        DataReaderQos q = reader_qos(kind);
        if (kind == "sensor") q.history().depth = 200;
        DataReader* r = subscriber_->create_datareader(t, q, l.get());
        if (!r) throw std::runtime_error("cannot create the reader of " + topic);
        listeners_.push_back(std::move(l));
    }

    /// The request writer and reply reader of a std_srvs/Trigger client of `service`.
    Client& client(const std::string& service) {
        std::lock_guard<std::mutex> g(clients_mutex_);
        auto& c = clients_[service];
        if (c) return *c;
        c = std::make_unique<Client>();
        std::string rq = "rq/" + service + "Request", rr = "rr/" + service + "Reply";
        c->req_topic = topic_of(rq, "std_srvs::srv::dds_::Trigger_Request_");
        c->rep_topic = topic_of(rr, "std_srvs::srv::dds_::Trigger_Response_");
        c->wl = std::make_unique<MatchListener>();
        c->wl->topic = rq;
        c->rl = std::make_unique<MatchListener>();
        c->rl->topic = rr;
        c->writer = publisher_->create_datawriter(c->req_topic, writer_qos("reliable"), c->wl.get());
        c->reader = subscriber_->create_datareader(c->rep_topic, reader_qos("reliable"), c->rl.get());
        if (!c->writer || !c->reader) throw std::runtime_error("cannot create the client " + service);
        return *c;
    }

    /// A std_srvs/Trigger call as rmw_fastrtps_cpp makes it (see the top of the file).
    void call(const std::string& service, double timeout_s) {
        Client& c = client(service);
        std::lock_guard<std::mutex> g(c.call_mutex);
        double deadline = now_s() + timeout_s;
        // A stock client waits for the service: both of its endpoints matched.
        while (now_s() < deadline) {
            PublicationMatchedStatus ps;
            SubscriptionMatchedStatus ss;
            c.writer->get_publication_matched_status(ps);
            c.reader->get_subscription_matched_status(ss);
            if (ps.current_count > 0 && ss.current_count > 0) break;
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
        TriggerRequest req;
        WriteParams wp;
        wp.related_sample_identity().writer_guid(c.reader->guid());
        double sent = now_s();
        if (!c.writer->write(&req, wp)) {
            emit_error("the request on " + service + " was not written");
            return;
        }
        SampleIdentity id = wp.sample_identity();
        while (now_s() < deadline) {
            TriggerResponse rep;
            SampleInfo info;
            while (c.reader->take_next_sample(&rep, &info) == ReturnCode_t::RETCODE_OK) {
                if (!info.valid_data) continue;
                const SampleIdentity& rel = info.related_sample_identity;
                bool by_reader = rel.writer_guid() == c.reader->guid();
                bool by_writer = rel.writer_guid() == id.writer_guid();
                if ((by_reader || by_writer) && rel.sequence_number() == id.sequence_number()) {
                    double t = now_s();
                    emit("{\"ev\":\"reply\",\"service\":" + js(service) + ",\"t\":" + jn(t) +
                         ",\"latency_s\":" + jn(t - sent) + ",\"header_ok\":true,\"guid\":" +
                         (by_reader ? "\"reader\"" : "\"writer\"") + ",\"msg\":" +
                         rep.json() + "}");
                    return;
                }
                std::ostringstream o;
                o << "reply on " << service << " for another request: related identity "
                  << rel.writer_guid() << " seq " << rel.sequence_number().to64long()
                  << " (sent " << id.writer_guid() << " seq " << id.sequence_number().to64long()
                  << ")";
                emit_error(o.str());
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(2));
        }
        emit("{\"ev\":\"timeout\",\"service\":" + js(service) + ",\"t\":" + jn(now_s()) + "}");
    }

    /// `pub TOPIC TYPE RATE_HZ DURATION_S LINEAR_X ANGULAR_Z [STAMP_AGE_S]`.
    void publish(const std::vector<std::string>& w) {
        if (w.size() < 7) throw std::runtime_error("pub: TOPIC TYPE RATE DURATION VX WZ [AGE]");
        std::string topic = w[1], type = w[2];
        double rate = std::stod(w[3]), dur = std::stod(w[4]);
        Twist tw;
        tw.linear.x = std::stod(w[5]);
        tw.angular.z = std::stod(w[6]);
        bool stamped = type == "geometry_msgs/TwistStamped";
        if (!stamped && type != "geometry_msgs/Twist")
            throw std::runtime_error("pub: type " + type + " not known to this peer");
        bool zero = w.size() > 7 && w[7] == "zero";
        double age = w.size() > 7 && !zero ? std::stod(w[7]) : 0.0;
        DataWriter* wr = writer_of(topic, stamped ? "geometry_msgs::msg::dds_::TwistStamped_"
                                                  : "geometry_msgs::msg::dds_::Twist_");
        stop_pub(topic);
        auto p = std::make_unique<Publishing>();
        Publishing* pp = p.get();
        p->thread = std::thread([=] {
            long n = 0;
            double start = now_s();
            while (true) {
                if (stamped) {
                    TwistStamped ts;
                    ts.twist = tw;
                    ts.header.frame_id = "base_link";
                    if (!zero) {
                        double wall = std::chrono::duration<double>(
                                          std::chrono::system_clock::now().time_since_epoch())
                                          .count() -
                                      age;
                        ts.header.stamp.sec = static_cast<int32_t>(std::floor(wall));
                        ts.header.stamp.nanosec =
                            static_cast<uint32_t>((wall - std::floor(wall)) * 1e9);
                    }
                    wr->write(&ts);
                } else {
                    Twist t = tw;
                    wr->write(&t);
                }
                n++;
                if (rate <= 0) break;
                double next = start + n / rate;
                if (next - start > dur || pp->stop) break;
                double wait = next - now_s();
                if (wait > 0) std::this_thread::sleep_for(std::chrono::duration<double>(wait));
            }
            emit("{\"ev\":\"published\",\"topic\":" + js(topic) + ",\"t\":" + jn(now_s()) +
                 ",\"n\":" + std::to_string(n) + "}");
        });
        pubs_[topic] = std::move(p);
    }

    void stop_pub(const std::string& topic) {
        auto it = pubs_.find(topic);
        if (it == pubs_.end()) return;
        it->second->stop = true;
        it->second->thread.join();
        pubs_.erase(it);
    }

    void stop_all() {
        while (!pubs_.empty()) stop_pub(pubs_.begin()->first);
    }

  private:
    template <class T>
    void reg(const std::string& dds) {
        TypeSupport ts(new RosType<T>(dds));
        ts.register_type(participant_);
    }

    Topic* topic_of(const std::string& name, const std::string& dds) {
        std::lock_guard<std::mutex> g(topics_mutex_);
        auto key = name + "|" + dds;
        auto it = topics_.find(key);
        if (it != topics_.end()) return it->second;
        Topic* t = participant_->create_topic(name, dds, TOPIC_QOS_DEFAULT);
        if (!t) throw std::runtime_error("cannot create the topic " + name + " (" + dds + ")");
        topics_[key] = t;
        return t;
    }

    DataWriter* writer_of(const std::string& topic, const std::string& dds) {
        auto key = topic + "|" + dds;
        auto it = writers_.find(key);
        if (it != writers_.end()) return it->second;
        auto l = std::make_unique<MatchListener>();
        l->topic = topic;
        DataWriter* w =
            publisher_->create_datawriter(topic_of(topic, dds), writer_qos("reliable"), l.get());
        if (!w) throw std::runtime_error("cannot create the writer of " + topic);
        listeners_.push_back(std::move(l));
        writers_[key] = w;
        return w;
    }

    DomainParticipant* participant_ = nullptr;
    Publisher* publisher_ = nullptr;
    Subscriber* subscriber_ = nullptr;
    std::mutex topics_mutex_, clients_mutex_;
    std::map<std::string, Topic*> topics_;
    std::map<std::string, DataWriter*> writers_;
    std::map<std::string, std::unique_ptr<Client>> clients_;
    std::map<std::string, std::unique_ptr<Publishing>> pubs_;
    std::vector<std::unique_ptr<MatchListener>> listeners_;
};

int main(int argc, char** argv) {
    int domain = 0;
    std::vector<std::string> subs, clients;
    for (int i = 1; i + 1 < argc; i += 2) {
        std::string a = argv[i];
        if (a == "--domain") domain = std::atoi(argv[i + 1]);
        else if (a == "--sub") subs.push_back(argv[i + 1]);
        else if (a == "--client") clients.push_back(argv[i + 1]);
        else {
            std::cerr << "peer: unknown argument " << a << "\n";
            return 2;
        }
    }
    emit("{\"ev\":\"start\",\"t\":" + jn(now_s()) + "}");
    std::unique_ptr<Node> node;
    try {
        node = std::make_unique<Node>(domain);
        for (auto& s : subs) node->subscribe(s);
        // Clients made with the node, as an rclcpp node makes them in its constructor.
        for (auto& c : clients) node->client(c);
    } catch (std::exception& e) {
        emit_error(e.what());
        return 1;
    }
    emit("{\"ev\":\"ready\",\"t\":" + jn(now_s()) + "}");
    std::vector<std::thread> calls;
    std::string line;
    while (std::getline(std::cin, line)) {
        std::istringstream in(line);
        std::vector<std::string> w;
        for (std::string s; in >> s;) w.push_back(s);
        if (w.empty()) continue;
        try {
            if (w[0] == "pub") {
                node->publish(w);
            } else if (w[0] == "stop_pub" && w.size() > 1) {
                node->stop_pub(w[1]);
            } else if (w[0] == "call" && w.size() > 2) {
                std::string service = w[1];
                double timeout = std::stod(w[2]);
                Node* n = node.get();
                calls.emplace_back([n, service, timeout] { n->call(service, timeout); });
            } else if (w[0] == "quit") {
                break;
            } else {
                emit_error("unknown command " + line);
            }
        } catch (std::exception& e) {
            emit_error(std::string(e.what()) + " in " + line);
        }
    }
    node->stop_all();
    for (auto& t : calls) t.join();
    // The participant is left to the process's end (deleting it with its entities is
    // Fast DDS's delete_contained_entities; the exit tears the sockets down anyway).
    std::_Exit(0);
}
