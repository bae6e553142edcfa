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
