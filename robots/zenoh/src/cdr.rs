//! ROS 2 messages as CDR: little-endian XCDR1 with the 4-byte encapsulation header
//! (`00 01 00 00`), the bytes a ROS 2 node publishes and that zenoh-bridge-ros2dds and
//! rmw_zenoh carry unchanged.
//!
//! Written here because the messages are three small fixed types: a general CDR crate would
//! bring serde derive machinery for what is a few dozen lines, and none we know follows the
//! ROS 2 type layouts by itself. Alignment is relative to the end of the encapsulation header;
//! a primitive is aligned to its size; a string is a u32 length (counting its NUL), the bytes
//! and a NUL; a sequence is a u32 count and its elements.
//!
//! ```
//! use sot_zenoh::cdr::{Float64MultiArray, Message};
//! let cmd = Float64MultiArray { data: vec![0.1, -0.2], ..Default::default() };
//! let bytes = cmd.to_cdr();
//! assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
//! assert_eq!(Float64MultiArray::from_cdr(&bytes).unwrap(), cmd);
//! ```

/// A message that could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// Fewer bytes than the message needs.
    #[error("CDR: the message ends at byte {at}; {needed} more needed for {what}")]
    Truncated {
        /// Offset (from the start of the buffer) where the read began.
        at: usize,
        /// Bytes missing.
        needed: usize,
        /// The field.
        what: &'static str,
    },
    /// Not little-endian plain CDR.
    #[error("CDR: unsupported encapsulation {0:02x?} (expected 00 01 00 00, little-endian CDR)")]
    Encapsulation([u8; 4]),
    /// A string that is not UTF-8 or not NUL-terminated.
    #[error("CDR: bad string at byte {0}")]
    BadString(usize),
    /// A sequence longer than the bytes that are left could hold.
    #[error("CDR: a sequence of {count} elements at byte {at} cannot fit in the message")]
    BadLength {
        /// Offset of the count.
        at: usize,
        /// The count read.
        count: u32,
    },
    /// Bytes left after the message.
    #[error("CDR: {0} bytes after the end of the message")]
    Trailing(usize),
}

const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Serialises CDR.
#[derive(Debug, Default)]
pub struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    /// A buffer holding the encapsulation header.
    pub fn new() -> Self {
        let mut buf = Vec::with_capacity(128);
        buf.extend_from_slice(&HEADER);
        Self { buf }
    }
    fn align(&mut self, n: usize) {
        while !(self.buf.len() - HEADER.len()).is_multiple_of(n) {
            self.buf.push(0);
        }
    }
    /// A u32.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// An i32.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A u8 (an octet: no alignment).
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// A bool, as one octet.
    pub fn bool(&mut self, v: bool) {
        self.u8(u8::from(v));
    }
    /// An f32.
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// An f64.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A string.
    pub fn string(&mut self, s: &str) {
        self.u32(len32(s.len() + 1));
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// A sequence length.
    pub fn seq_len(&mut self, n: usize) {
        self.u32(len32(n));
    }
    /// A sequence of f64.
    pub fn f64s(&mut self, v: &[f64]) {
        self.seq_len(v.len());
        for x in v {
            self.f64(*x);
        }
    }
    /// The bytes.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// CDR lengths are u32: longer messages do not exist on a ROS 2 topic.
fn len32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// Reads CDR.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// Checks the encapsulation header.
    pub fn new(buf: &'a [u8]) -> Result<Self, CdrError> {
        let head: [u8; 4] =
            buf.get(..4)
                .and_then(|h| h.try_into().ok())
                .ok_or(CdrError::Truncated {
                    at: 0,
                    needed: 4 - buf.len().min(4),
                    what: "the encapsulation header",
                })?;
        if head != HEADER {
            return Err(CdrError::Encapsulation(head));
        }
        Ok(Self { buf, pos: 4 })
    }
    fn align(&mut self, n: usize) {
        let rel = self.pos - HEADER.len();
        self.pos += (n - rel % n) % n;
    }
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], CdrError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len());
        match end {
            Some(e) => {
                let s = &self.buf[self.pos..e];
                self.pos = e;
                Ok(s)
            }
            None => Err(CdrError::Truncated {
                at: self.pos,
                needed: n - self.buf.len().saturating_sub(self.pos).min(n),
                what,
            }),
        }
    }
    /// A u32.
    pub fn u32(&mut self, what: &'static str) -> Result<u32, CdrError> {
        self.align(4);
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    /// An i32.
    pub fn i32(&mut self, what: &'static str) -> Result<i32, CdrError> {
        self.align(4);
        let b = self.take(4, what)?;
        Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    /// A u8.
    pub fn u8(&mut self, what: &'static str) -> Result<u8, CdrError> {
        let b = self.take(1, what)?;
        Ok(b[0])
    }
    /// An f32.
    pub fn f32(&mut self, what: &'static str) -> Result<f32, CdrError> {
        self.align(4);
        let b = self.take(4, what)?;
        Ok(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    /// An f64.
    pub fn f64(&mut self, what: &'static str) -> Result<f64, CdrError> {
        self.align(8);
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }
    /// A string.
    pub fn string(&mut self, what: &'static str) -> Result<String, CdrError> {
        let at = self.pos;
        let n = self.seq_len(1, what)?;
        let b = self.take(n, what)?;
        match b.split_last() {
            Some((0, s)) => std::str::from_utf8(s)
                .map(str::to_owned)
                .map_err(|_| CdrError::BadString(at)),
            // A zero length is what some writers send for an empty string.
            None => Ok(String::new()),
            Some(_) => Err(CdrError::BadString(at)),
        }
    }
    /// A sequence length whose elements take at least `min_size` bytes each, checked against
    /// the bytes left (so a corrupt count cannot make the caller allocate gigabytes).
    pub fn seq_len(&mut self, min_size: usize, what: &'static str) -> Result<usize, CdrError> {
        let at = self.pos;
        let count = self.u32(what)?;
        let left = self.buf.len() - self.pos;
        let n = count as usize;
        if n.saturating_mul(min_size.max(1)) > left {
            return Err(CdrError::BadLength { at, count });
        }
        Ok(n)
    }
    /// A sequence of f64.
    pub fn f64s(&mut self, what: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.seq_len(8, what)?;
        (0..n).map(|_| self.f64(what)).collect()
    }
    /// Checks that the whole buffer was read (up to alignment padding).
    pub fn finish(self) -> Result<(), CdrError> {
        let left = self.buf.len() - self.pos;
        // Writers pad the end to a multiple of 4.
        if left < 4 && self.buf[self.pos..].iter().all(|b| *b == 0) {
            Ok(())
        } else {
            Err(CdrError::Trailing(left))
        }
    }
}

/// A ROS 2 message with its CDR form.
pub trait Message: Sized {
    /// The ROS 2 type name, as `sensor_msgs/msg/JointState`.
    const TYPE: &'static str;
    /// Writes the fields.
    fn write(&self, w: &mut Writer);
    /// Reads the fields.
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError>;
    /// The whole message, encapsulation header included.
    fn to_cdr(&self) -> Vec<u8> {
        let mut w = Writer::new();
        self.write(&mut w);
        w.finish()
    }
    /// Decodes a whole message.
    fn from_cdr(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = Reader::new(bytes)?;
        let m = Self::read(&mut r)?;
        r.finish()?;
        Ok(m)
    }
}

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, below 1e9.
    pub nanosec: u32,
}

impl Time {
    /// Seconds as a float.
    pub fn as_secs_f64(self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Header {
    /// When.
    pub stamp: Time,
    /// The frame.
    pub frame_id: String,
}

impl Header {
    fn write(&self, w: &mut Writer) {
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(&self.frame_id);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        let sec = r.i32("header.stamp.sec")?;
        let nanosec = r.u32("header.stamp.nanosec")?;
        Ok(Self {
            stamp: Time { sec, nanosec },
            frame_id: r.string("header.frame_id")?,
        })
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointState {
    /// Stamp and frame.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad or m), one per name, or empty.
    pub position: Vec<f64>,
    /// Velocities, one per name, or empty.
    pub velocity: Vec<f64>,
    /// Efforts, one per name, or empty.
    pub effort: Vec<f64>,
}

impl Message for JointState {
    const TYPE: &'static str = "sensor_msgs/msg/JointState";
    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        w.seq_len(self.name.len());
        for n in &self.name {
            w.string(n);
        }
        w.f64s(&self.position);
        w.f64s(&self.velocity);
        w.f64s(&self.effort);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        let header = Header::read(r)?;
        let n = r.seq_len(5, "name")?;
        let name = (0..n).map(|_| r.string("name")).collect::<Result<_, _>>()?;
        Ok(Self {
            header,
            name,
            position: r.f64s("position")?,
            velocity: r.f64s("velocity")?,
            effort: r.f64s("effort")?,
        })
    }
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MultiArrayDimension {
    /// Label.
    pub label: String,
    /// Size of this dimension.
    pub size: u32,
    /// Stride.
    pub stride: u32,
}

/// `std_msgs/msg/Float64MultiArray`: the velocity command.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Float64MultiArray {
    /// `layout.dim`.
    pub dim: Vec<MultiArrayDimension>,
    /// `layout.data_offset`.
    pub data_offset: u32,
    /// The values.
    pub data: Vec<f64>,
}

impl Message for Float64MultiArray {
    const TYPE: &'static str = "std_msgs/msg/Float64MultiArray";
    fn write(&self, w: &mut Writer) {
        w.seq_len(self.dim.len());
        for d in &self.dim {
            w.string(&d.label);
            w.u32(d.size);
            w.u32(d.stride);
        }
        w.u32(self.data_offset);
        w.f64s(&self.data);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        let n = r.seq_len(12, "layout.dim")?;
        let dim = (0..n)
            .map(|_| {
                Ok(MultiArrayDimension {
                    label: r.string("layout.dim.label")?,
                    size: r.u32("layout.dim.size")?,
                    stride: r.u32("layout.dim.stride")?,
                })
            })
            .collect::<Result<_, CdrError>>()?;
        Ok(Self {
            dim,
            data_offset: r.u32("layout.data_offset")?,
            data: r.f64s("data")?,
        })
    }
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PoseStamped {
    /// Stamp and frame.
    pub header: Header,
    /// Position x, y, z.
    pub position: [f64; 3],
    /// Orientation quaternion x, y, z, w (ROS order).
    pub orientation: [f64; 4],
}

impl Message for PoseStamped {
    const TYPE: &'static str = "geometry_msgs/msg/PoseStamped";
    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        for v in self.position.iter().chain(&self.orientation) {
            w.f64(*v);
        }
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        let header = Header::read(r)?;
        let mut p = [0.0; 3];
        for v in &mut p {
            *v = r.f64("pose.position")?;
        }
        let mut q = [0.0; 4];
        for v in &mut q {
            *v = r.f64("pose.orientation")?;
        }
        Ok(Self {
            header,
            position: p,
            orientation: q,
        })
    }
}

/// `std_msgs/msg/String`: the link's status reports, as JSON text.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

impl Message for StringMsg {
    const TYPE: &'static str = "std_msgs/msg/String";
    fn write(&self, w: &mut Writer) {
        w.string(&self.data);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            data: r.string("data")?,
        })
    }
}

/// Reads `N` doubles in a row (a fixed-size array: no count before it).
fn read_array<const N: usize>(
    r: &mut Reader<'_>,
    what: &'static str,
) -> Result<[f64; N], CdrError> {
    let mut a = [0.0; N];
    for v in &mut a {
        *v = r.f64(what)?;
    }
    Ok(a)
}

/// `geometry_msgs/msg/TransformStamped`: where `child_frame_id` is in `header.frame_id`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// The frame placed.
    pub child_frame_id: String,
    /// Translation x, y, z.
    pub translation: [f64; 3],
    /// Rotation quaternion x, y, z, w (ROS order).
    pub rotation: [f64; 4],
}

impl TransformStamped {
    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        w.string(&self.child_frame_id);
        for v in self.translation.iter().chain(&self.rotation) {
            w.f64(*v);
        }
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read(r)?,
            child_frame_id: r.string("child_frame_id")?,
            translation: read_array(r, "transform.translation")?,
            rotation: read_array(r, "transform.rotation")?,
        })
    }
}

/// `tf2_msgs/msg/TFMessage`: the frames of `/tf`.
///
/// ```
/// use sot_zenoh::cdr::{Message, TfMessage, TransformStamped};
/// let m = TfMessage { transforms: vec![TransformStamped {
///     child_frame_id: "panda_link1".into(),
///     rotation: [0.0, 0.0, 0.0, 1.0],
///     ..Default::default()
/// }] };
/// assert_eq!(TfMessage::from_cdr(&m.to_cdr()).unwrap(), m);
/// ```
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TfMessage {
    /// One per frame.
    pub transforms: Vec<TransformStamped>,
}

impl Message for TfMessage {
    const TYPE: &'static str = "tf2_msgs/msg/TFMessage";
    fn write(&self, w: &mut Writer) {
        w.seq_len(self.transforms.len());
        for t in &self.transforms {
            t.write(w);
        }
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        // A transform is at least 4 + 4 + 4 + 4 + 56 bytes.
        let n = r.seq_len(72, "transforms")?;
        let mut transforms = Vec::with_capacity(n);
        for _ in 0..n {
            transforms.push(TransformStamped::read(r)?);
        }
        Ok(Self { transforms })
    }
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped`: an estimate and its 6×6 covariance (row
/// major, x y z and rotations about x y z).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseWithCovarianceStamped {
    /// Stamp and frame.
    pub header: Header,
    /// Position x, y, z.
    pub position: [f64; 3],
    /// Orientation quaternion x, y, z, w (ROS order).
    pub orientation: [f64; 4],
    /// Covariance, row major.
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovarianceStamped {
    fn default() -> Self {
        Self {
            header: Header::default(),
            position: [0.0; 3],
            orientation: [0.0, 0.0, 0.0, 1.0],
            covariance: [0.0; 36],
        }
    }
}

impl Message for PoseWithCovarianceStamped {
    const TYPE: &'static str = "geometry_msgs/msg/PoseWithCovarianceStamped";
    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        for v in self
            .position
            .iter()
            .chain(&self.orientation)
            .chain(&self.covariance)
        {
            w.f64(*v);
        }
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read(r)?,
            position: read_array(r, "pose.pose.position")?,
            orientation: read_array(r, "pose.pose.orientation")?,
            covariance: read_array(r, "pose.covariance")?,
        })
    }
}

/// `visualization_msgs/msg/Marker` (ROS 2 Humble and later: with the texture and mesh-file
/// fields, written empty): one shape of a scene, for Foxglove's 3D panel and RViz.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Stamp and frame.
    pub header: Header,
    /// Namespace; `ns` and `id` name the marker.
    pub ns: String,
    /// Identifier within `ns`.
    pub id: i32,
    /// Shape: [`Marker::ARROW`], [`Marker::CUBE`], [`Marker::SPHERE`],
    /// [`Marker::TRIANGLE_LIST`], …
    pub kind: i32,
    /// [`Marker::ADD`] or [`Marker::DELETE`].
    pub action: i32,
    /// Position x, y, z.
    pub position: [f64; 3],
    /// Orientation quaternion x, y, z, w.
    pub orientation: [f64; 4],
    /// Size along x, y, z (an arrow: length, shaft and head diameters).
    pub scale: [f64; 3],
    /// Colour r, g, b, a in 0–1.
    pub color: [f32; 4],
    /// How long it stays, zero for ever.
    pub lifetime: Time,
    /// Whether it moves with its frame.
    pub frame_locked: bool,
    /// Points (a triangle list: three per triangle).
    pub points: Vec<[f64; 3]>,
    /// Text (text markers).
    pub text: String,
}

impl Marker {
    /// An arrow.
    pub const ARROW: i32 = 0;
    /// A box.
    pub const CUBE: i32 = 1;
    /// A sphere (an ellipsoid by `scale`).
    pub const SPHERE: i32 = 2;
    /// Triangles from `points`.
    pub const TRIANGLE_LIST: i32 = 11;
    /// Add or replace.
    pub const ADD: i32 = 0;
    /// Remove the marker `ns`/`id`.
    pub const DELETE: i32 = 2;
}

impl Default for Marker {
    fn default() -> Self {
        Self {
            header: Header::default(),
            ns: String::new(),
            id: 0,
            kind: Self::CUBE,
            action: Self::ADD,
            position: [0.0; 3],
            orientation: [0.0, 0.0, 0.0, 1.0],
            scale: [1.0; 3],
            color: [1.0; 4],
            lifetime: Time::default(),
            frame_locked: false,
            points: Vec::new(),
            text: String::new(),
        }
    }
}

impl Marker {
    fn write(&self, w: &mut Writer) {
        self.header.write(w);
        w.string(&self.ns);
        w.i32(self.id);
        w.i32(self.kind);
        w.i32(self.action);
        for v in self
            .position
            .iter()
            .chain(&self.orientation)
            .chain(&self.scale)
        {
            w.f64(*v);
        }
        for c in self.color {
            w.f32(c);
        }
        w.i32(self.lifetime.sec);
        w.u32(self.lifetime.nanosec);
        w.bool(self.frame_locked);
        w.seq_len(self.points.len());
        for p in &self.points {
            for v in p {
                w.f64(*v);
            }
        }
        // colors: none (the marker's own colour).
        w.seq_len(0);
        // texture_resource, texture (header, format, data), uv_coordinates: none.
        w.string("");
        Header::default().write(w);
        w.string("");
        w.seq_len(0);
        w.seq_len(0);
        w.string(&self.text);
        // mesh_resource, mesh_file (filename, data), mesh_use_embedded_materials.
        w.string("");
        w.string("");
        w.seq_len(0);
        w.bool(false);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        let header = Header::read(r)?;
        let ns = r.string("ns")?;
        let id = r.i32("id")?;
        let kind = r.i32("type")?;
        let action = r.i32("action")?;
        let position = read_array(r, "pose.position")?;
        let orientation = read_array(r, "pose.orientation")?;
        let scale = read_array(r, "scale")?;
        let mut color = [0.0f32; 4];
        for c in &mut color {
            *c = r.f32("color")?;
        }
        let lifetime = Time {
            sec: r.i32("lifetime.sec")?,
            nanosec: r.u32("lifetime.nanosec")?,
        };
        let frame_locked = r.u8("frame_locked")? != 0;
        let n = r.seq_len(24, "points")?;
        let mut points = Vec::with_capacity(n);
        for _ in 0..n {
            points.push(read_array(r, "points")?);
        }
        for _ in 0..r.seq_len(16, "colors")? {
            for _ in 0..4 {
                r.f32("colors")?;
            }
        }
        r.string("texture_resource")?;
        Header::read(r)?;
        r.string("texture.format")?;
        for _ in 0..r.seq_len(1, "texture.data")? {
            r.u8("texture.data")?;
        }
        for _ in 0..r.seq_len(8, "uv_coordinates")? {
            r.f32("uv_coordinates")?;
            r.f32("uv_coordinates")?;
        }
        let text = r.string("text")?;
        r.string("mesh_resource")?;
        r.string("mesh_file.filename")?;
        for _ in 0..r.seq_len(1, "mesh_file.data")? {
            r.u8("mesh_file.data")?;
        }
        r.u8("mesh_use_embedded_materials")?;
        Ok(Self {
            header,
            ns,
            id,
            kind,
            action,
            position,
            orientation,
            scale,
            color,
            lifetime,
            frame_locked,
            points,
            text,
        })
    }
}

/// `visualization_msgs/msg/MarkerArray`.
///
/// ```
/// use sot_zenoh::cdr::{Marker, MarkerArray, Message};
/// let m = MarkerArray { markers: vec![Marker { ns: "scene".into(), id: 1, ..Default::default() }] };
/// assert_eq!(MarkerArray::from_cdr(&m.to_cdr()).unwrap(), m);
/// ```
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MarkerArray {
    /// The markers.
    pub markers: Vec<Marker>,
}

impl Message for MarkerArray {
    const TYPE: &'static str = "visualization_msgs/msg/MarkerArray";
    fn write(&self, w: &mut Writer) {
        w.seq_len(self.markers.len());
        for m in &self.markers {
            m.write(w);
        }
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        let n = r.seq_len(100, "markers")?;
        let mut markers = Vec::with_capacity(n);
        for _ in 0..n {
            markers.push(Marker::read(r)?);
        }
        Ok(Self { markers })
    }
}
