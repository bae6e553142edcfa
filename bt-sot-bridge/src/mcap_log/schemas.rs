//! The message definitions written into the file, so that a reader needs nothing else to
//! decode it: ROS 2 `.msg` text (the `ros2msg` schema encoding: the type's own fields, then
//! each type it uses after a line of 80 `=` and `MSG: package/Type`), and the JSON schemas of
//! the JSON channels (kept in the channels' metadata: see [`super`]).

const SEP: &str =
    "================================================================================\n";

fn with_deps(main: &str, deps: &[(&str, &str)]) -> String {
    let mut s = main.to_owned();
    for (name, text) in deps {
        s += SEP;
        s += "MSG: ";
        s += name;
        s += "\n";
        s += text;
    }
    s
}

const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
const HEADER: (&str, &str) = (
    "std_msgs/Header",
    "builtin_interfaces/Time stamp\nstring frame_id\n",
);
const POINT: (&str, &str) = ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n");
const VECTOR3: (&str, &str) = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n");
const QUATERNION: (&str, &str) = (
    "geometry_msgs/Quaternion",
    "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
);
const POSE: (&str, &str) = (
    "geometry_msgs/Pose",
    "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
);

/// `std_msgs/msg/String`.
pub fn string() -> String {
    "string data\n".to_owned()
}

/// `tf2_msgs/msg/TFMessage`.
pub fn tf_message() -> String {
    with_deps(
        "geometry_msgs/TransformStamped[] transforms\n",
        &[
            (
                "geometry_msgs/TransformStamped",
                "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
            ),
            HEADER,
            TIME,
            (
                "geometry_msgs/Transform",
                "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
            ),
            VECTOR3,
            QUATERNION,
        ],
    )
}

/// `sensor_msgs/msg/JointState`.
pub fn joint_state() -> String {
    with_deps(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        &[HEADER, TIME],
    )
}

/// `geometry_msgs/msg/PoseStamped`.
pub fn pose_stamped() -> String {
    with_deps(
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
        &[HEADER, TIME, POSE, POINT, QUATERNION],
    )
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped`.
pub fn pose_with_covariance_stamped() -> String {
    with_deps(
        "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n",
        &[
            HEADER,
            TIME,
            (
                "geometry_msgs/PoseWithCovariance",
                "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
            ),
            POSE,
            POINT,
            QUATERNION,
        ],
    )
}

/// `/sot/tasks`: the active tasks at one time.
pub fn tasks() -> String {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "sot_bt.Tasks",
        "description": "The Stack-of-Tasks' active tasks after one control cycle",
        "type": "object",
        "required": ["t", "tasks"],
        "properties": {
            "t": {"type": "number", "description": "run time, s"},
            "tasks": {"type": "array", "items": {
                "type": "object",
                "required": ["name", "priority", "type", "error", "constraint"],
                "properties": {
                    "name": {"type": "string", "description": "the BT node that set it"},
                    "priority": {"type": "integer", "description": "1 = highest"},
                    "type": {"type": "string"},
                    "error": {"type": ["number", "null"], "description": "‖e‖ after the solve"},
                    "constraint": {"type": "boolean"},
                    "margin": {"type": ["number", "null"], "description": "a constraint's distance to its bound"},
                    "frame": {"type": ["string", "null"]},
                    "goal": {"type": ["object", "null"], "properties": {
                        "position": {"type": "array", "items": {"type": "number"}},
                        "orientation": {"type": ["array", "null"], "items": {"type": "number"},
                            "description": "x, y, z, w"}
                    }},
                    "plane": {"type": ["object", "null"], "properties": {
                        "normal": {"type": "array", "items": {"type": "number"}},
                        "offset": {"type": "number"}
                    }}
                }
            }}
        }
    })
    .to_string()
}

/// `/bt/transitions`: one status change of one node.
pub fn transition() -> String {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "sot_bt.BtTransition",
        "description": "A behaviour-tree node's status changed (the .btlog's records)",
        "type": "object",
        "required": ["t", "uid", "path", "name", "prev", "status"],
        "properties": {
            "t": {"type": "number", "description": "run time, s (the tree's clock)"},
            "uid": {"type": "integer", "description": "the node's uid, as in the .btlog and Groot2"},
            "path": {"type": "string"},
            "name": {"type": "string"},
            "prev": {"enum": ["IDLE", "RUNNING", "SUCCESS", "FAILURE", "SKIPPED"]},
            "status": {"enum": ["IDLE", "RUNNING", "SUCCESS", "FAILURE", "SKIPPED"]}
        }
    })
    .to_string()
}

/// `visualization_msgs/msg/MarkerArray` (ROS 2 Humble and later).
pub fn marker_array() -> String {
    with_deps(
        "visualization_msgs/Marker[] markers\n",
        &[
            (
                "visualization_msgs/Marker",
                "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n\
                 int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n\
                 int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n\
                 int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n\
                 std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n\
                 geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n\
                 builtin_interfaces/Duration lifetime\nbool frame_locked\n\
                 geometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\n\
                 string texture_resource\nsensor_msgs/CompressedImage texture\n\
                 visualization_msgs/UVCoordinate[] uv_coordinates\nstring text\n\
                 string mesh_resource\nvisualization_msgs/MeshFile mesh_file\n\
                 bool mesh_use_embedded_materials\n",
            ),
            HEADER,
            TIME,
            POSE,
            POINT,
            QUATERNION,
            VECTOR3,
            (
                "std_msgs/ColorRGBA",
                "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
            ),
            ("builtin_interfaces/Duration", "int32 sec\nuint32 nanosec\n"),
            (
                "sensor_msgs/CompressedImage",
                "std_msgs/Header header\nstring format\nuint8[] data\n",
            ),
            ("visualization_msgs/UVCoordinate", "float32 u\nfloat32 v\n"),
            (
                "visualization_msgs/MeshFile",
                "string filename\nuint8[] data\n",
            ),
        ],
    )
}

/// `/bt/tree`: the instantiated tree.
pub fn tree() -> String {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "sot_bt.BtTree",
        "type": "object",
        "required": ["xml"],
        "properties": {"xml": {"type": "string",
            "description": "BehaviorTree.CPP's WriteTreeToXML with metadata: every node with its _uid"}}
    })
    .to_string()
}
