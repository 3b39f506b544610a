//! A bounded, streaming reader of URDF text: what the physics needs and
//! nothing else.
//!
//! A URDF comes from any client (`AddRobot`), so this reader is written for
//! untrusted input. It walks quick-xml's event stream (a pull parser, no
//! recursion) and checks its bounds *before* anything else sees the
//! document: the text size ([`MAX_URDF_BYTES`]), the element nesting depth
//! ([`MAX_XML_DEPTH`]), the number of links and joints ([`MAX_LINKS`]),
//! the attributes per element ([`MAX_ATTRIBUTES`]) and the name lengths
//! ([`MAX_NAME_BYTES`]). Memory is therefore bounded by a small multiple of
//! the input size and the stack by a constant.
//!
//! It keeps only what the simulation uses: each link's name and
//! `<inertial>`, and each joint's name, type, origin, parent, child, axis,
//! limit and mimic. Everything else is skipped *without being parsed*, and
//! counted for the model's summary: `<visual>` (with its materials and
//! textures: a visual-only `<texture />` without a filename made urdf-rs
//! refuse iCub), `<collision>` (the robot makes no contacts; meshes among
//! them are counted), robot-level `<material>`, `<gazebo>`,
//! `<transmission>`, `<ros2_control>` and any other extension, and the
//! joint's `<dynamics>`, `<calibration>` and `<safety_controller>`.
//!
//! Semantics follow ROS's URDF parser (urdfdom) where the physics depends
//! on them: a missing `<origin>` is the identity, a missing `<axis>` is
//! `1 0 0`, `quat_xyzw` is read from URDF version 1.1 on, and the first of
//! repeated single elements counts. Numbers must be plain finite decimals
//! (`nan`, `inf` and stray tokens are refused, naming the element); their
//! physical ranges are checked by the model (`model.rs`).

use std::collections::BTreeMap;

use quick_xml::Reader;
use quick_xml::events::{BytesStart, Event};

use crate::{MAX_ATTRIBUTES, MAX_LINKS, MAX_NAME_BYTES, MAX_URDF_BYTES, MAX_XML_DEPTH, SimError};

/// A pose: translation (m) and fixed-axis roll, pitch, yaw (rad).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Pose {
    pub(crate) xyz: [f64; 3],
    pub(crate) rpy: [f64; 3],
}

/// A link's `<inertial>`: mass (kg), centre of mass pose, and inertia
/// `[ixx, ixy, ixz, iyy, iyz, izz]` (kg·m²) about the centre of mass in
/// that pose's frame. All zero when the link has none.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Inertial {
    pub(crate) origin: Pose,
    pub(crate) mass: f64,
    pub(crate) inertia: [f64; 6],
}

/// A URDF link as the physics sees it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RawLink {
    pub(crate) name: String,
    pub(crate) inertial: Inertial,
}

/// URDF joint types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum JointKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
    Floating,
    Planar,
    /// Not in the URDF specification, but accepted by urdf-rs.
    Spherical,
}

impl JointKind {
    fn parse(s: &str) -> Option<Self> {
        Some(match s.trim() {
            "revolute" => Self::Revolute,
            "continuous" => Self::Continuous,
            "prismatic" => Self::Prismatic,
            "fixed" => Self::Fixed,
            "floating" => Self::Floating,
            "planar" => Self::Planar,
            "spherical" => Self::Spherical,
            _ => return None,
        })
    }

    /// The URDF spelling.
    pub(crate) fn as_str(self) -> &'static str {
        match self {
            Self::Revolute => "revolute",
            Self::Continuous => "continuous",
            Self::Prismatic => "prismatic",
            Self::Fixed => "fixed",
            Self::Floating => "floating",
            Self::Planar => "planar",
            Self::Spherical => "spherical",
        }
    }
}

/// A joint's `<limit>`: positions in rad (m for prismatic), effort N·m,
/// velocity rad/s. Absent attributes are `None`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Limit {
    pub(crate) lower: Option<f64>,
    pub(crate) upper: Option<f64>,
    pub(crate) effort: Option<f64>,
    pub(crate) velocity: Option<f64>,
}

/// A joint's `<mimic>`: it follows `joint` as `multiplier · q + offset`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Mimic {
    pub(crate) joint: String,
    pub(crate) multiplier: f64,
    pub(crate) offset: f64,
}

/// A URDF joint as the physics sees it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RawJoint {
    pub(crate) name: String,
    pub(crate) kind: JointKind,
    pub(crate) origin: Pose,
    pub(crate) parent: String,
    pub(crate) child: String,
    /// As written (not normalised); `1 0 0` when absent.
    pub(crate) axis: [f64; 3],
    pub(crate) limit: Option<Limit>,
    pub(crate) mimic: Option<Mimic>,
}

/// What was skipped, for the model's summary lines.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Skipped {
    /// `<collision>` elements (not simulated: no contacts).
    pub(crate) collisions: usize,
    /// Of which have a `<mesh>` geometry (meshes are not loaded).
    pub(crate) collision_meshes: usize,
    /// `<visual>` elements (with their materials and textures).
    pub(crate) visuals: usize,
    /// Other elements skipped whole, by name: robot-level `material`,
    /// `gazebo`, `transmission`, ..., and repeated single elements.
    pub(crate) other: BTreeMap<String, usize>,
}

/// A URDF document reduced to what the physics uses.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Document {
    pub(crate) name: String,
    pub(crate) links: Vec<RawLink>,
    pub(crate) joints: Vec<RawJoint>,
    pub(crate) skipped: Skipped,
}

/// Where the reader is in the document.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Frame {
    Robot,
    Link,
    Inertial,
    Joint,
    Collision,
    CollisionGeometry,
    /// Inside an element whose content is not read.
    Skip,
}

/// Partial `<inertial>`: `<mass>` and `<inertia>` may come in any order.
#[derive(Debug, Default)]
struct InertialDraft {
    origin: Option<Pose>,
    mass: Option<f64>,
    inertia: Option<[f64; 6]>,
}

#[derive(Debug)]
struct LinkDraft {
    name: String,
    inertial: Option<InertialDraft>,
}

#[derive(Debug)]
struct JointDraft {
    name: String,
    kind: JointKind,
    origin: Option<Pose>,
    parent: Option<String>,
    child: Option<String>,
    axis: Option<[f64; 3]>,
    limit: Option<Limit>,
    mimic: Option<Mimic>,
}

/// Reads a URDF document. Every bound is checked here; see the module
/// documentation.
pub(crate) fn read(text: &str) -> Result<Document, SimError> {
    if text.len() > MAX_URDF_BYTES {
        return Err(SimError::TooLarge {
            what: "URDF text (bytes)".into(),
            value: text.len(),
            limit: MAX_URDF_BYTES,
        });
    }
    let mut reader = Reader::from_str(text);
    reader.config_mut().trim_text(true);
    reader.config_mut().check_end_names = true;
    let mut st = State::default();
    loop {
        let at = reader.buffer_position();
        let event = reader.read_event().map_err(|e| {
            SimError::Parse(format!(
                "XML error at byte {}: {e}",
                reader.error_position()
            ))
        })?;
        match event {
            Event::Start(e) => {
                let frame = st.open(&reader, &e, at)?;
                st.path.push(frame);
            }
            Event::Empty(e) => {
                let frame = st.open(&reader, &e, at)?;
                st.path.push(frame);
                st.close()?;
            }
            Event::End(_) => st.close()?,
            Event::Eof => break,
            // Text, comments, CDATA, processing instructions, the XML
            // declaration, a DOCTYPE (its entities are never expanded) and
            // entity references in text carry nothing the physics uses.
            _ => {}
        }
    }
    if let Some(open) = st.path.len().checked_sub(1) {
        return Err(SimError::Parse(format!(
            "the document ends inside an element ({} still open)",
            open + 1
        )));
    }
    let Some(name) = st.robot_name else {
        return Err(SimError::Parse("no <robot> element".into()));
    };
    Ok(Document {
        name,
        links: st.links,
        joints: st.joints,
        skipped: st.skipped,
    })
}

#[derive(Debug, Default)]
struct State {
    path: Vec<Frame>,
    /// URDF version ≥ 1.1: `quat_xyzw` is read.
    quat: bool,
    robot_name: Option<String>,
    robot_closed: bool,
    link: Option<LinkDraft>,
    joint: Option<JointDraft>,
    links: Vec<RawLink>,
    joints: Vec<RawJoint>,
    skipped: Skipped,
}

impl State {
    /// Handles an opening tag; returns the frame its content is read in.
    fn open(
        &mut self,
        reader: &Reader<&[u8]>,
        e: &BytesStart<'_>,
        at: u64,
    ) -> Result<Frame, SimError> {
        let depth = self.path.len() + 1;
        if depth > MAX_XML_DEPTH {
            return Err(SimError::TooLarge {
                what: format!("XML nesting depth (at byte {at})"),
                value: depth,
                limit: MAX_XML_DEPTH,
            });
        }
        let qname = e.name();
        if qname.prefix().is_some_and(|p| p.as_ref() == b"xacro") {
            return Err(SimError::Parse(format!(
                "<{}> at byte {at}: this is an unexpanded xacro file; run `xacro` on it to get the URDF",
                String::from_utf8_lossy(qname.as_ref())
            )));
        }
        let local = e.local_name();
        let tag = std::str::from_utf8(local.as_ref()).unwrap_or("?");
        let Some(&parent) = self.path.last() else {
            return self.open_root(reader, e, tag, at);
        };
        Ok(match (parent, tag) {
            (Frame::Skip, _) => Frame::Skip,
            (Frame::Robot, "link") => {
                if self.links.len() >= MAX_LINKS {
                    return Err(SimError::TooLarge {
                        what: "links".into(),
                        value: self.links.len() + 1,
                        limit: MAX_LINKS,
                    });
                }
                let a = attributes(reader, e, "<link>", &["name"])?;
                let name = required_name(a[0].as_deref(), "<link>", at)?;
                self.link = Some(LinkDraft {
                    name,
                    inertial: None,
                });
                Frame::Link
            }
            (Frame::Robot, "joint") => {
                if self.joints.len() >= MAX_LINKS {
                    return Err(SimError::TooLarge {
                        what: "joints".into(),
                        value: self.joints.len() + 1,
                        limit: MAX_LINKS,
                    });
                }
                let a = attributes(reader, e, "<joint>", &["name", "type"])?;
                let name = required_name(a[0].as_deref(), "<joint>", at)?;
                let Some(ty) = a[1].as_deref() else {
                    return Err(SimError::Parse(format!("joint `{name}` has no type")));
                };
                let Some(kind) = JointKind::parse(ty) else {
                    return Err(SimError::Value {
                        item: format!("joint `{name}`"),
                        field: "type".into(),
                        value: ty.into(),
                        expected: "one of revolute, continuous, prismatic, fixed, floating, planar"
                            .into(),
                    });
                };
                self.joint = Some(JointDraft {
                    name,
                    kind,
                    origin: None,
                    parent: None,
                    child: None,
                    axis: None,
                    limit: None,
                    mimic: None,
                });
                Frame::Joint
            }
            (Frame::Link, "inertial") => match &mut self.link {
                Some(l) if l.inertial.is_none() => {
                    l.inertial = Some(InertialDraft::default());
                    Frame::Inertial
                }
                _ => self.skip("inertial (repeated)"),
            },
            (Frame::Link, "visual") => {
                self.skipped.visuals += 1;
                Frame::Skip
            }
            (Frame::Link, "collision") => {
                self.skipped.collisions += 1;
                Frame::Collision
            }
            (Frame::Collision, "geometry") => Frame::CollisionGeometry,
            (Frame::CollisionGeometry, "mesh") => {
                self.skipped.collision_meshes += 1;
                Frame::Skip
            }
            (Frame::Inertial, "origin") => {
                let item = self.link_item();
                let pose = self.pose(reader, e, &item)?;
                if let Some(i) = self.inertial() {
                    i.origin.get_or_insert(pose);
                }
                Frame::Skip
            }
            (Frame::Inertial, "mass") => {
                let item = self.link_item();
                let a = attributes(reader, e, "<mass>", &["value"])?;
                let mass = match a[0].as_deref() {
                    Some(v) => number(&item, "<mass value>", v)?,
                    None => 0.0,
                };
                if let Some(i) = self.inertial() {
                    i.mass.get_or_insert(mass);
                }
                Frame::Skip
            }
            (Frame::Inertial, "inertia") => {
                let item = self.link_item();
                const KEYS: [&str; 6] = ["ixx", "ixy", "ixz", "iyy", "iyz", "izz"];
                let a = attributes(reader, e, "<inertia>", &KEYS)?;
                let mut inertia = [0.0; 6];
                for ((v, slot), key) in a.iter().zip(&mut inertia).zip(KEYS) {
                    if let Some(v) = v {
                        *slot = number(&item, &format!("<inertia {key}>"), v)?;
                    }
                }
                if let Some(i) = self.inertial() {
                    i.inertia.get_or_insert(inertia);
                }
                Frame::Skip
            }
            (Frame::Joint, "origin") => {
                let item = self.joint_item();
                let pose = self.pose(reader, e, &item)?;
                if let Some(j) = &mut self.joint {
                    j.origin.get_or_insert(pose);
                }
                Frame::Skip
            }
            (Frame::Joint, "parent" | "child") => {
                let item = self.joint_item();
                let a = attributes(reader, e, tag, &["link"])?;
                let Some(link) = a[0].as_deref() else {
                    return Err(SimError::Parse(format!("{item}: <{tag}> has no link")));
                };
                let link = bounded_name(link, &format!("{item}: <{tag} link>"))?;
                if let Some(j) = &mut self.joint {
                    let slot = if tag == "parent" {
                        &mut j.parent
                    } else {
                        &mut j.child
                    };
                    slot.get_or_insert(link);
                }
                Frame::Skip
            }
            (Frame::Joint, "axis") => {
                let item = self.joint_item();
                let a = attributes(reader, e, "<axis>", &["xyz"])?;
                let axis = match a[0].as_deref() {
                    Some(v) => numbers::<3>(&item, "<axis xyz>", v)?,
                    None => [1.0, 0.0, 0.0],
                };
                if let Some(j) = &mut self.joint {
                    j.axis.get_or_insert(axis);
                }
                Frame::Skip
            }
            (Frame::Joint, "limit") => {
                let item = self.joint_item();
                const KEYS: [&str; 4] = ["lower", "upper", "effort", "velocity"];
                let a = attributes(reader, e, "<limit>", &KEYS)?;
                let mut v = [None; 4];
                for ((raw, slot), key) in a.iter().zip(&mut v).zip(KEYS) {
                    if let Some(raw) = raw {
                        *slot = Some(number(&item, &format!("<limit {key}>"), raw)?);
                    }
                }
                let limit = Limit {
                    lower: v[0],
                    upper: v[1],
                    effort: v[2],
                    velocity: v[3],
                };
                if let Some(j) = &mut self.joint {
                    j.limit.get_or_insert(limit);
                }
                Frame::Skip
            }
            (Frame::Joint, "mimic") => {
                let item = self.joint_item();
                let a = attributes(reader, e, "<mimic>", &["joint", "multiplier", "offset"])?;
                let Some(master) = a[0].as_deref() else {
                    return Err(SimError::Parse(format!("{item}: <mimic> has no joint")));
                };
                let master = bounded_name(master, &format!("{item}: <mimic joint>"))?;
                let multiplier = match a[1].as_deref() {
                    Some(v) => number(&item, "<mimic multiplier>", v)?,
                    None => 1.0,
                };
                let offset = match a[2].as_deref() {
                    Some(v) => number(&item, "<mimic offset>", v)?,
                    None => 0.0,
                };
                if let Some(j) = &mut self.joint {
                    j.mimic.get_or_insert(Mimic {
                        joint: master,
                        multiplier,
                        offset,
                    });
                }
                Frame::Skip
            }
            // Joint content the physics does not use, read by no one.
            (Frame::Joint, "dynamics" | "calibration" | "safety_controller") => Frame::Skip,
            (Frame::Robot, other) => self.skip(other),
            // Anything else inside a link, joint, inertial or collision.
            _ => Frame::Skip,
        })
    }

    fn open_root(
        &mut self,
        reader: &Reader<&[u8]>,
        e: &BytesStart<'_>,
        tag: &str,
        at: u64,
    ) -> Result<Frame, SimError> {
        if tag != "robot" {
            return Err(SimError::Parse(format!(
                "the root element is <{tag}>, not <robot>"
            )));
        }
        if self.robot_closed || self.robot_name.is_some() {
            return Err(SimError::Parse(format!(
                "a second <robot> element at byte {at}"
            )));
        }
        let a = attributes(reader, e, "<robot>", &["name", "version"])?;
        let name = match a[0].as_deref() {
            Some(n) => bounded_name(n, "<robot name>")?,
            None => String::new(),
        };
        // Like urdfdom: a missing or malformed version is 1.0.
        self.quat = a[1]
            .as_deref()
            .and_then(|v| {
                let (major, minor) = v.trim().split_once('.')?;
                Some((major.parse::<u32>().ok()?, minor.parse::<u32>().ok()?))
            })
            .is_some_and(|v| v >= (1, 1));
        self.robot_name = Some(name);
        Ok(Frame::Robot)
    }

    /// Handles a closing tag.
    fn close(&mut self) -> Result<(), SimError> {
        match self.path.pop() {
            Some(Frame::Robot) => self.robot_closed = true,
            Some(Frame::Link) => {
                if let Some(l) = self.link.take() {
                    let inertial = match l.inertial {
                        None => Inertial::default(),
                        Some(d) => Inertial {
                            origin: d.origin.unwrap_or_default(),
                            mass: d.mass.unwrap_or(0.0),
                            inertia: d.inertia.unwrap_or([0.0; 6]),
                        },
                    };
                    self.links.push(RawLink {
                        name: l.name,
                        inertial,
                    });
                }
            }
            Some(Frame::Joint) => {
                if let Some(j) = self.joint.take() {
                    let (Some(parent), Some(child)) = (j.parent, j.child) else {
                        return Err(SimError::Parse(format!(
                            "joint `{}` needs a <parent link> and a <child link>",
                            j.name
                        )));
                    };
                    self.joints.push(RawJoint {
                        name: j.name,
                        kind: j.kind,
                        origin: j.origin.unwrap_or_default(),
                        parent,
                        child,
                        axis: j.axis.unwrap_or([1.0, 0.0, 0.0]),
                        limit: j.limit,
                        mimic: j.mimic,
                    });
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn skip(&mut self, what: &str) -> Frame {
        // `what` is an element name from the document: cap the number of
        // distinct names kept, so a document of a million different tags
        // does not grow the summary.
        if self.skipped.other.len() < 64 || self.skipped.other.contains_key(what) {
            *self.skipped.other.entry(what.to_owned()).or_default() += 1;
        }
        Frame::Skip
    }

    fn inertial(&mut self) -> Option<&mut InertialDraft> {
        self.link.as_mut().and_then(|l| l.inertial.as_mut())
    }

    fn link_item(&self) -> String {
        format!(
            "link `{}`",
            self.link.as_ref().map_or("?", |l| l.name.as_str())
        )
    }

    fn joint_item(&self) -> String {
        format!(
            "joint `{}`",
            self.joint.as_ref().map_or("?", |j| j.name.as_str())
        )
    }

    /// Reads an `<origin xyz rpy [quat_xyzw]>`.
    fn pose(
        &self,
        reader: &Reader<&[u8]>,
        e: &BytesStart<'_>,
        item: &str,
    ) -> Result<Pose, SimError> {
        let a = attributes(reader, e, "<origin>", &["xyz", "rpy", "quat_xyzw"])?;
        let mut pose = Pose::default();
        if let Some(v) = a[0].as_deref() {
            pose.xyz = numbers::<3>(item, "<origin xyz>", v)?;
        }
        if let Some(v) = a[1].as_deref() {
            pose.rpy = numbers::<3>(item, "<origin rpy>", v)?;
        }
        if let (true, Some(q)) = (self.quat, a[2].as_deref()) {
            if a[1].is_some() {
                return Err(SimError::Parse(format!(
                    "{item}: <origin> gives both rpy and quat_xyzw"
                )));
            }
            let q = numbers::<4>(item, "<origin quat_xyzw>", q)?;
            pose.rpy = quaternion_to_rpy(q).ok_or_else(|| SimError::Value {
                item: item.into(),
                field: "<origin quat_xyzw>".into(),
                value: format!("{q:?}"),
                expected: "a non-zero quaternion".into(),
            })?;
        }
        Ok(pose)
    }
}

/// The values of the attributes named `keys` (by local name), in that
/// order; others are ignored. At most [`MAX_ATTRIBUTES`] are read.
fn attributes<const N: usize>(
    reader: &Reader<&[u8]>,
    e: &BytesStart<'_>,
    element: &str,
    keys: &[&str; N],
) -> Result<[Option<String>; N], SimError> {
    let mut out: [Option<String>; N] = std::array::from_fn(|_| None);
    // Duplicate checks are quadratic in the attribute count; the count is
    // bounded below, and a repeated attribute keeps its first value.
    let mut attrs = e.attributes();
    attrs.with_checks(false);
    for (i, a) in attrs.enumerate() {
        if i >= MAX_ATTRIBUTES {
            return Err(SimError::TooLarge {
                what: format!("attributes of {element}"),
                value: i + 1,
                limit: MAX_ATTRIBUTES,
            });
        }
        let a = a.map_err(|err| {
            SimError::Parse(format!(
                "{element} at byte {}: {err}",
                reader.buffer_position()
            ))
        })?;
        let key = a.key.local_name();
        let Some(k) = keys.iter().position(|k| k.as_bytes() == key.as_ref()) else {
            continue;
        };
        if out[k].is_some() {
            continue;
        }
        let value = a
            .decode_and_unescape_value(reader.decoder())
            .map_err(|err| SimError::Parse(format!("{element} {}: {err}", keys[k])))?;
        out[k] = Some(value.into_owned());
    }
    Ok(out)
}

fn required_name(name: Option<&str>, element: &str, at: u64) -> Result<String, SimError> {
    match name {
        Some(n) if !n.trim().is_empty() => bounded_name(n, &format!("{element} name")),
        _ => Err(SimError::Parse(format!(
            "{element} at byte {at} has no name"
        ))),
    }
}

fn bounded_name(name: &str, what: &str) -> Result<String, SimError> {
    if name.len() > MAX_NAME_BYTES {
        return Err(SimError::TooLarge {
            what: format!("{what} (bytes)"),
            value: name.len(),
            limit: MAX_NAME_BYTES,
        });
    }
    Ok(name.to_owned())
}

/// One finite number.
fn number(item: &str, field: &str, text: &str) -> Result<f64, SimError> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(SimError::Value {
            item: item.into(),
            field: field.into(),
            value: shorten(text),
            expected: "a finite number".into(),
        }),
    }
}

/// Exactly `N` finite numbers separated by white space.
fn numbers<const N: usize>(item: &str, field: &str, text: &str) -> Result<[f64; N], SimError> {
    let mut out = [0.0; N];
    let mut tokens = text.split_ascii_whitespace();
    let bad = || SimError::Value {
        item: item.into(),
        field: field.into(),
        value: shorten(text),
        expected: format!("{N} finite numbers"),
    };
    for slot in &mut out {
        let t = tokens.next().ok_or_else(bad)?;
        *slot = match t.parse::<f64>() {
            Ok(v) if v.is_finite() => v,
            _ => return Err(bad()),
        };
    }
    if tokens.next().is_some() {
        return Err(bad());
    }
    Ok(out)
}

/// A value quoted in an error, cut to 40 characters.
fn shorten(text: &str) -> String {
    let mut s: String = text.chars().take(40).collect();
    if s.len() < text.len() {
        s.push('…');
    }
    s
}

/// Fixed-axis roll, pitch, yaw (rad) of the quaternion `[x, y, z, w]`
/// (normalised first); `None` for a zero quaternion. Near the pitch
/// singularity (|sin pitch| ≥ 0.99999) roll is set to zero and the yaw
/// carries the rest, as urdfdom does.
fn quaternion_to_rpy([x, y, z, w]: [f64; 4]) -> Option<[f64; 3]> {
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    if !(norm > 0.0 && norm.is_finite()) {
        return None;
    }
    let (x, y, z, w) = (x / norm, y / norm, z / norm, w / norm);
    let sin_pitch = 2.0 * (w * y - x * z);
    Some(if sin_pitch >= 0.99999 {
        [0.0, std::f64::consts::FRAC_PI_2, 2.0 * (-x).atan2(y)]
    } else if sin_pitch <= -0.99999 {
        [0.0, -std::f64::consts::FRAC_PI_2, 2.0 * x.atan2(-y)]
    } else {
        [
            (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y)),
            sin_pitch.asin(),
            (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)),
        ]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_what_the_physics_uses_and_counts_the_rest() {
        let doc = read(
            r#"<?xml version="1.0"?>
            <!DOCTYPE robot>
            <robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">
              <material name="blue"><color rgba="0 0 1 1"/><texture/></material>
              <link name="a">
                <inertial><mass value=" 2 "/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>
                  <origin xyz="0 0 0.1"/></inertial>
                <visual><geometry><mesh/></geometry><material><texture/></material></visual>
                <collision><geometry><mesh filename="a.stl"/></geometry></collision>
                <collision><geometry><box size="1 1 1"/></geometry></collision>
              </link>
              <link name="b"/>
              <gazebo reference="a"><plugin><deep><deeper/></deep></plugin></gazebo>
              <joint name="j" type="continuous"><parent link="a"/><child link="b"/>
                <dynamics damping="nonsense"/><mimic joint="k" multiplier="2"/></joint>
            </robot>"#,
        )
        .expect("read");
        assert_eq!(doc.name, "r");
        assert_eq!(doc.links.len(), 2);
        assert_eq!(doc.links[0].inertial.mass, 2.0);
        assert_eq!(doc.links[0].inertial.origin.xyz, [0.0, 0.0, 0.1]);
        assert_eq!(doc.links[1].inertial, Inertial::default());
        let j = &doc.joints[0];
        assert_eq!((j.kind, j.axis), (JointKind::Continuous, [1.0, 0.0, 0.0]));
        let m = j.mimic.as_ref().expect("mimic");
        assert_eq!((m.joint.as_str(), m.multiplier, m.offset), ("k", 2.0, 0.0));
        let s = &doc.skipped;
        assert_eq!((s.visuals, s.collisions, s.collision_meshes), (1, 2, 1));
        assert_eq!(s.other.get("material"), Some(&1));
        assert_eq!(s.other.get("gazebo"), Some(&1));
    }

    #[test]
    fn quat_xyzw_is_read_from_version_1_1() {
        let doc = |version: &str| {
            read(&format!(
                r#"<robot name="r" version="{version}"><link name="a"/><link name="b"/>
                <joint name="j" type="fixed"><origin quat_xyzw="0 0 0.7071068 0.7071068"/>
                <parent link="a"/><child link="b"/></joint></robot>"#
            ))
            .expect("read")
        };
        let yaw = doc("1.1").joints[0].origin.rpy[2];
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-6, "{yaw}");
        assert_eq!(doc("1.0").joints[0].origin.rpy, [0.0; 3]);
    }

    #[test]
    fn malformed_input_is_an_error_naming_the_element() {
        let cases = [
            ("<robot", "XML error"),
            ("<model/>", "not <robot>"),
            ("<robot/><robot/>", "second <robot>"),
            (r#"<robot><link/></robot>"#, "has no name"),
            (r#"<robot><xacro:macro name="m"/></robot>"#, "xacro"),
            (
                r#"<robot><link name="a"><inertial><mass value="nan"/></inertial></link></robot>"#,
                "link `a`: <mass value> = \"nan\"",
            ),
            (
                r#"<robot><joint name="j" type="revolute"><axis xyz="0 1"/></joint></robot>"#,
                "joint `j`: <axis xyz>",
            ),
            (
                r#"<robot><joint name="j" type="revolute"><axis xyz="0 1 0 0"/></joint></robot>"#,
                "3 finite numbers",
            ),
            (
                r#"<robot><joint name="j" type="hinge"/></robot>"#,
                "joint `j`: type",
            ),
            (
                r#"<robot><joint name="j" type="fixed"><parent link="a"/></joint></robot>"#,
                "needs a <parent link> and a <child link>",
            ),
            (r#"<robot><link name="&bogus;"/></robot>"#, "<link> name"),
        ];
        for (text, wanted) in cases {
            let e = read(text).expect_err(text).to_string();
            assert!(e.contains(wanted), "{text}: {e}");
        }
    }

    #[test]
    fn bounds_are_checked_while_streaming() {
        let deep = format!(
            "<robot>{}{}</robot>",
            "<a>".repeat(100_000),
            "</a>".repeat(100_000)
        );
        let e = read(&deep).expect_err("deep");
        assert!(
            matches!(&e, SimError::TooLarge { limit, .. } if *limit == MAX_XML_DEPTH),
            "{e}"
        );
        let many: String = (0..=MAX_LINKS)
            .map(|i| format!("<link name=\"l{i}\"/>"))
            .collect();
        let e = read(&format!("<robot>{many}</robot>")).expect_err("links");
        assert!(e.to_string().contains("links"), "{e}");
        let huge = " ".repeat(MAX_URDF_BYTES + 1);
        assert!(matches!(read(&huge), Err(SimError::TooLarge { .. })));
        let attrs: String = (0..100).map(|i| format!(" a{i}=\"1\"")).collect();
        let e = read(&format!("<robot><link name=\"x\"{attrs}/></robot>")).expect_err("attrs");
        assert!(e.to_string().contains("attributes"), "{e}");
        let long = "n".repeat(MAX_NAME_BYTES + 1);
        let e = read(&format!("<robot><link name=\"{long}\"/></robot>")).expect_err("name");
        assert!(e.to_string().contains("bytes"), "{e}");
    }
}
