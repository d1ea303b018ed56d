"""An independent check of `aoifusion import rosbag` / `import mcap`: writes a ROS 1 bag and a
ROS 2 bag (MCAP storage, CDR) with the `rosbags` package (pure Python, its own serializers
and type stores: ROS1_NOETIC, ROS2_HUMBLE) holding the same sensor_msgs/Imu,
geometry_msgs/PoseStamped, tf2_msgs/TFMessage (ROS 2 only), sensor_msgs/Range (UWB, anchor
in the frame id; rangefinder with one reading without return) and std_msgs/String messages.

    python3 -m venv /tmp/rb && /tmp/rb/bin/pip install rosbags
    cd /tmp/x && /tmp/rb/bin/python bench/ros_crosscheck.py   # writes real1.bag, real2/real2.mcap
    printf 'id,x,y,z\n0,0,0,2\n1,8,0,2\n2,8,6,2\n3,0,6,2\n' > anchors.csv
    aoifusion import rosbag --bag real1.bag --out r1 --uwb-topic /uwb --anchors anchors.csv \
        --imu-topic /imu --truth-topic /mocap --height-topic /height
    aoifusion import mcap --file real2/real2.mcap --out r2 ... (the same flags)
    for f in uwb imu truth height; do cmp r1/$f.csv r2/$f.csv; done

Results in docs/results/importers.md.
"""
import numpy as np, math
from rosbags.typesys import Stores, get_typestore
from rosbags.rosbag1 import Writer as W1
from rosbags.rosbag2 import Writer as W2, StoragePlugin

def msgs(ts, ros2):
    T = ts.types
    Time = T['builtin_interfaces/msg/Time']
    Header = T['std_msgs/msg/Header']
    V = T['geometry_msgs/msg/Vector3']; Q = T['geometry_msgs/msg/Quaternion']; P = T['geometry_msgs/msg/Point']
    Pose = T['geometry_msgs/msg/Pose']; PS = T['geometry_msgs/msg/PoseStamped']
    Imu = T['sensor_msgs/msg/Imu']; Rg = T['sensor_msgs/msg/Range']
    TS = T['geometry_msgs/msg/TransformStamped']; TF = T.get('tf2_msgs/msg/TFMessage'); Tr = T['geometry_msgs/msg/Transform']
    Str = T['std_msgs/msg/String']
    def hdr(ns, frame):
        t = Time(sec=ns // 10**9, nanosec=ns % 10**9)
        return Header(seq=0, stamp=t, frame_id=frame) if not ros2 else Header(stamp=t, frame_id=frame)
    out = []
    t0 = 1_700_000_000 * 10**9
    cov = np.zeros(9)
    for k in range(400):
        ns = t0 + k * 5_000_000
        m = Imu(header=hdr(ns, 'imu'), orientation=Q(x=0., y=0., z=0., w=1.), orientation_covariance=cov,
                angular_velocity=V(x=0.01 * k, y=-0.02, z=0.3), angular_velocity_covariance=cov,
                linear_acceleration=V(x=0.1, y=0.2 * math.sin(k / 10), z=9.81), linear_acceleration_covariance=cov)
        out.append(('/imu', 'sensor_msgs/msg/Imu', ns, m))
    for k in range(100):
        ns = t0 + 2_500_000 + k * 20_000_000
        yaw = 0.01 * k
        q = Q(x=0., y=0., z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        out.append(('/mocap', 'geometry_msgs/msg/PoseStamped', ns,
                    PS(header=hdr(ns, 'world'), pose=Pose(position=P(x=1 + 0.01 * k, y=2., z=0.5 + 0.001 * k), orientation=q))))
        if TF is None:
            continue
        tf = TF(transforms=[TS(header=hdr(ns, 'world'), child_frame_id='cam', transform=Tr(translation=V(x=9., y=9., z=9.), rotation=q)),
                            TS(header=hdr(ns, 'world'), child_frame_id='base_link', transform=Tr(translation=V(x=1 + 0.01 * k, y=2., z=0.5 + 0.001 * k), rotation=q))])
        out.append(('/tf', 'tf2_msgs/msg/TFMessage', ns, tf))
    for k in range(80):
        ns = t0 + 7_000_000 + k * 25_000_000
        a = [0, 1, 2, 3][k % 4]
        out.append(('/uwb', 'sensor_msgs/msg/Range', ns, Rg(header=hdr(ns, str(a)), radiation_type=2, field_of_view=0.1,
                                                          min_range=0.0, max_range=100.0, range=np.float32(3.0 + 0.01 * k))))
        out.append(('/height', 'sensor_msgs/msg/Range', ns + 1000, Rg(header=hdr(ns + 1000, 'lidar'), radiation_type=1, field_of_view=0.1,
                                                          min_range=0.1, max_range=8.0, range=np.float32(0.5 + 0.001 * k) if k != 5 else np.float32('inf'))))
    out.append(('/rosout_text', 'std_msgs/msg/String', t0 + 10**9, Str(data='hello')))
    out.sort(key=lambda m: m[2])
    return out

ts1 = get_typestore(Stores.ROS1_NOETIC)
with W1('real1.bag') as w:
    conns = {}
    for topic, ty, ns, m in msgs(ts1, False):
        if topic not in conns:
            conns[topic] = w.add_connection(topic, ty, typestore=ts1)
        w.write(conns[topic], ns, ts1.serialize_ros1(m, ty))
ts2 = get_typestore(Stores.ROS2_HUMBLE)
with W2('real2', version=8, storage_plugin=StoragePlugin.MCAP) as w:
    conns = {}
    for topic, ty, ns, m in msgs(ts2, True):
        if topic not in conns:
            conns[topic] = w.add_connection(topic, ty, typestore=ts2)
        w.write(conns[topic], ns, ts2.serialize_cdr(m, ty))
# expected values, for the comparison
import csv
with open('expected_imu.csv', 'w') as f:
    for k in range(400):
        f.write(f"{k*0.005!r},{0.1!r},{0.2*math.sin(k/10)!r},{9.81!r},{0.01*k!r},{-0.02!r},{0.3!r}\n")
