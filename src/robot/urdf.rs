//! Reading URDF files into a [`RobotModel`], through `urdf-rs` (the version `k` uses).
//!
//! Tolerances, each a file the project must read:
//! * **Unbound namespace prefixes.** The UR5e, UR3e and Robotiq files of airo-models carry
//!   `drake:` attributes and elements (`<limit drake:acceleration="2.5" .../>`,
//!   `<drake:collision_filter_group>`) without declaring `xmlns:drake`, which a namespace-aware
//!   XML parser (and so urdf-rs) rejects with "Unbound namespace prefix". Before parsing we **bind**
//!   every prefix used in an element or attribute name but never declared, by adding
//!   `xmlns:PREFIX="..."` to the `<robot>` start tag (`http://drake.mit.edu` for `drake`). Nothing
//!   is removed and line numbers in error messages stay those of the file. The bound elements and
//!   attributes are then ignored, as URDF readers ignore unknown content.
//! * **`continuous` joints without `<limit>`**, or with a `<limit>` that has no lower/upper (Kinova
//!   Gen3): no position limit; a zero velocity or effort reads as "not given".
//! * **Meshes** are kept by file name and never opened (the vendored files ship no meshes).
//!
//! Refused, with an error naming the file and the element: a file that cannot be read, text that
//! is not XML or not a `<robot>`, duplicate link or joint names, a joint whose parent or child is
//! not a declared link, a link with two parent joints, several roots or a cycle (not a tree), a
//! revolute or prismatic joint without lower/upper limits, non-finite numbers, a zero axis,
//! floating/planar/spherical joints, mimic joints whose leader is missing, fixed or itself a mimic.

use std::borrow::Cow;
use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Translation3, Unit, Vector3};

use super::error::RobotError;
use super::kin_bridge::KinTree;
use super::model::{Collision, Joint, JointKind, JointLimits, Link, Mimic, RobotModel, Shape};
use crate::geometry::transform::rotation_from_rpy;

/// The namespace URI bound to the `drake:` prefix (Drake's own).
pub const DRAKE_NAMESPACE: &str = "http://drake.mit.edu";

/// Reads and validates the URDF file at `path`.
pub fn read(path: &Path) -> Result<RobotModel, RobotError> {
    let text = std::fs::read_to_string(path).map_err(|e| RobotError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    parse(&text, &path.display().to_string())
}

/// Parses and validates URDF text; `source_name` (a path, or any label) names it in errors.
pub fn parse(text: &str, source_name: &str) -> Result<RobotModel, RobotError> {
    let bound = bind_unbound_prefixes(text).map_err(|message| RobotError::Parse {
        source_name: source_name.to_owned(),
        message,
    })?;
    let robot = urdf_rs::read_from_string(&bound).map_err(|e| RobotError::Parse {
        source_name: source_name.to_owned(),
        message: e.to_string(),
    })?;
    build(&robot, source_name)
}

/// Is `c` a character that may start an XML name (ASCII subset; enough for prefixes)?
fn is_name_start(c: u8) -> bool {
    c.is_ascii_alphabetic() || c == b'_'
}

fn is_name_char(c: u8) -> bool {
    is_name_start(c) || c.is_ascii_digit() || c == b'-' || c == b'.'
}

/// Adds an `xmlns:P` declaration to the `<robot>` start tag for every prefix `P` that is used in an
/// element name (`<P:x`, `</P:x`) or attribute name (` P:x=`) but declared nowhere in the text.
/// Comments, processing instructions and CDATA are skipped. Returns the text unchanged (borrowed)
/// when there is nothing to bind; an error when there is no `<robot>` element at all.
pub fn bind_unbound_prefixes(text: &str) -> Result<Cow<'_, str>, String> {
    let bytes = text.as_bytes();
    let mut used: Vec<String> = Vec::new();
    let mut declared: HashSet<String> = HashSet::new();
    let mut robot_tag_end: Option<usize> = None; // index just after "<robot"
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] != b'<' {
            i += 1;
            continue;
        }
        let rest = &text[i..];
        // skip markup that holds free text
        let skip_to = |close: &str| {
            rest.find(close)
                .map_or(bytes.len(), |p| i + p + close.len())
        };
        if rest.starts_with("<!--") {
            i = skip_to("-->");
            continue;
        }
        if rest.starts_with("<![CDATA[") {
            i = skip_to("]]>");
            continue;
        }
        if rest.starts_with("<?") || rest.starts_with("<!") {
            i = skip_to(">");
            continue;
        }
        // a start or end tag: scan to its closing '>' outside quotes
        let is_end_tag = bytes.get(i + 1) == Some(&b'/');
        let mut j = (if is_end_tag { i + 2 } else { i + 1 }).min(bytes.len());
        let name_start = j;
        while j < bytes.len() && (is_name_char(bytes[j]) || bytes[j] == b':') {
            j += 1;
        }
        let tag_name = &text[name_start..j];
        if tag_name == "robot" && robot_tag_end.is_none() && !is_end_tag {
            robot_tag_end = Some(j);
        }
        if let Some((prefix, _)) = tag_name.split_once(':') {
            used.push(prefix.to_owned());
        }
        // attributes
        let mut quote: Option<u8> = None;
        while j < bytes.len() {
            let c = bytes[j];
            match quote {
                Some(q) => {
                    if c == q {
                        quote = None;
                    }
                    j += 1;
                }
                None if c == b'"' || c == b'\'' => {
                    quote = Some(c);
                    j += 1;
                }
                None if c == b'>' => break,
                None if is_name_start(c) && bytes[j - 1].is_ascii_whitespace() => {
                    let a = j;
                    while j < bytes.len() && (is_name_char(bytes[j]) || bytes[j] == b':') {
                        j += 1;
                    }
                    let attr = &text[a..j];
                    if let Some((prefix, local)) = attr.split_once(':') {
                        if prefix == "xmlns" {
                            declared.insert(local.to_owned());
                        } else {
                            used.push(prefix.to_owned());
                        }
                    }
                }
                None => j += 1,
            }
        }
        i = j + 1;
    }
    let Some(insert_at) = robot_tag_end else {
        return Err("no <robot> element".to_owned());
    };
    let mut missing: Vec<String> = Vec::new();
    for p in used {
        if p != "xml" && p != "xmlns" && !declared.contains(&p) && !missing.contains(&p) {
            missing.push(p);
        }
    }
    if missing.is_empty() {
        return Ok(Cow::Borrowed(text));
    }
    let mut declarations = String::new();
    for p in &missing {
        let uri = if p == "drake" {
            DRAKE_NAMESPACE.to_owned()
        } else {
            format!("urn:stereograsp:unbound-prefix:{p}")
        };
        declarations.push_str(&format!(" xmlns:{p}=\"{uri}\""));
    }
    let mut out = String::with_capacity(text.len() + declarations.len());
    out.push_str(&text[..insert_at]);
    out.push_str(&declarations);
    out.push_str(&text[insert_at..]);
    Ok(Cow::Owned(out))
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn pose_from(
    pose: &urdf_rs::Pose,
    source_name: &str,
    element: &str,
) -> Result<Isometry3<f64>, RobotError> {
    if !finite3(&pose.xyz) || !finite3(&pose.rpy) {
        return Err(RobotError::invalid(
            source_name,
            element,
            format!(
                "<origin> is not finite: xyz {:?} rpy {:?}",
                pose.xyz.0, pose.rpy.0
            ),
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(pose.xyz[0], pose.xyz[1], pose.xyz[2]),
        rotation_from_rpy(pose.rpy[0], pose.rpy[1], pose.rpy[2]),
    ))
}

fn shape_from(
    g: &urdf_rs::Geometry,
    source_name: &str,
    element: &str,
) -> Result<Shape, RobotError> {
    let positive = |what: &str, v: f64| -> Result<f64, RobotError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(RobotError::invalid(
                source_name,
                element,
                format!("{what} must be a finite length >= 0 m, found {v}"),
            ))
        }
    };
    Ok(match g {
        urdf_rs::Geometry::Box { size } => Shape::Box {
            size_m: Vector3::new(
                positive("box size x", size[0])?,
                positive("box size y", size[1])?,
                positive("box size z", size[2])?,
            ),
        },
        urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
            radius_m: positive("cylinder radius", *radius)?,
            length_m: positive("cylinder length", *length)?,
        },
        urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
            radius_m: positive("capsule radius", *radius)?,
            length_m: positive("capsule length", *length)?,
        },
        urdf_rs::Geometry::Sphere { radius } => Shape::Sphere {
            radius_m: positive("sphere radius", *radius)?,
        },
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let s = scale.map_or([1.0; 3], |s| s.0);
            Shape::Mesh {
                filename: filename.clone(),
                scale: Vector3::new(s[0], s[1], s[2]),
            }
        }
    })
}

/// Validates the parsed robot and builds the model.
fn build(robot: &urdf_rs::Robot, source_name: &str) -> Result<RobotModel, RobotError> {
    if robot.links.is_empty() {
        return Err(RobotError::invalid(
            source_name,
            format!("robot {:?}", robot.name),
            "has no <link>",
        ));
    }
    let mut link_index: HashMap<String, usize> = HashMap::new();
    let mut links = Vec::with_capacity(robot.links.len());
    for (i, l) in robot.links.iter().enumerate() {
        let element = format!("link {:?}", l.name);
        if link_index.insert(l.name.clone(), i).is_some() {
            return Err(RobotError::invalid(
                source_name,
                element,
                "is declared twice (link names must be unique)",
            ));
        }
        let mut collisions = Vec::with_capacity(l.collision.len());
        for c in &l.collision {
            collisions.push(Collision {
                link_from_shape: pose_from(&c.origin, source_name, &element)?,
                shape: shape_from(&c.geometry, source_name, &element)?,
            });
        }
        links.push(Link {
            name: l.name.clone(),
            parent_joint: None,
            collisions,
        });
    }

    let mut joint_index: HashMap<String, usize> = HashMap::new();
    for (i, j) in robot.joints.iter().enumerate() {
        if joint_index.insert(j.name.clone(), i).is_some() {
            return Err(RobotError::invalid(
                source_name,
                format!("joint {:?}", j.name),
                "is declared twice (joint names must be unique)",
            ));
        }
    }

    let mut joints = Vec::with_capacity(robot.joints.len());
    for (i, j) in robot.joints.iter().enumerate() {
        let element = format!("joint {:?}", j.name);
        let kind = match j.joint_type {
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            ref other => {
                return Err(RobotError::Unsupported {
                    source_name: source_name.to_owned(),
                    element,
                    what: format!(
                        "joint type {other:?} (expected fixed, revolute, continuous or prismatic)"
                    ),
                })
            }
        };
        let find_link = |name: &str, role: &str| {
            link_index.get(name).copied().ok_or_else(|| {
                RobotError::invalid(
                    source_name,
                    &element,
                    format!("{role} link {name:?} is not a declared <link>"),
                )
            })
        };
        let parent_link = find_link(&j.parent.link, "parent")?;
        let child_link = find_link(&j.child.link, "child")?;
        if parent_link == child_link {
            return Err(RobotError::invalid(
                source_name,
                element,
                format!("parent and child are the same link {:?}", j.parent.link),
            ));
        }
        if let Some(previous) = links[child_link].parent_joint {
            return Err(RobotError::invalid(
                source_name,
                element,
                format!(
                    "link {:?} is already the child of joint {:?}: a URDF must be a tree (one parent per link)",
                    j.child.link, robot.joints[previous].name
                ),
            ));
        }
        links[child_link].parent_joint = Some(i);
        let parent_from_joint = pose_from(&j.origin, source_name, &element)?;
        let axis = if kind.is_movable() {
            let a = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
            if !finite3(&j.axis.xyz) || a.norm() < 1e-9 {
                return Err(RobotError::invalid(
                    source_name,
                    element,
                    format!(
                        "<axis xyz> must be a finite non-zero vector, found {:?}",
                        j.axis.xyz.0
                    ),
                ));
            }
            Unit::new_normalize(a)
        } else {
            Vector3::x_axis()
        };
        let l = &j.limit;
        for (what, v) in [
            ("lower", l.lower),
            ("upper", l.upper),
            ("velocity", l.velocity),
            ("effort", l.effort),
        ] {
            if !v.is_finite() {
                return Err(RobotError::invalid(
                    source_name,
                    &element,
                    format!("<limit {what}> is not finite ({v})"),
                ));
            }
        }
        let positive = |v: f64| if v > 0.0 { Some(v) } else { None };
        let limits = match kind {
            JointKind::Fixed | JointKind::Continuous => JointLimits {
                lower: None,
                upper: None,
                velocity: positive(l.velocity),
                effort: positive(l.effort),
            },
            JointKind::Revolute | JointKind::Prismatic => {
                if l.lower == 0.0 && l.upper == 0.0 && l.velocity == 0.0 {
                    return Err(RobotError::invalid(
                        source_name,
                        element,
                        format!(
                            "a {} joint needs <limit lower=.. upper=.. velocity=..>; none found",
                            if kind == JointKind::Revolute {
                                "revolute"
                            } else {
                                "prismatic"
                            }
                        ),
                    ));
                }
                if l.lower > l.upper {
                    return Err(RobotError::invalid(
                        source_name,
                        element,
                        format!(
                            "<limit> lower {} is above upper {} (expected lower <= upper)",
                            l.lower, l.upper
                        ),
                    ));
                }
                JointLimits {
                    lower: Some(l.lower),
                    upper: Some(l.upper),
                    velocity: positive(l.velocity),
                    effort: positive(l.effort),
                }
            }
        };
        joints.push(Joint {
            name: j.name.clone(),
            kind,
            parent_link,
            child_link,
            parent_from_joint,
            axis,
            limits,
            mimic: None,
        });
    }

    // mimic couplings
    for (i, j) in robot.joints.iter().enumerate() {
        let Some(m) = &j.mimic else { continue };
        let element = format!("joint {:?}", j.name);
        let Some(&leader) = joint_index.get(&m.joint) else {
            return Err(RobotError::invalid(
                source_name,
                element,
                format!("<mimic joint={:?}> names no joint of this robot", m.joint),
            ));
        };
        if !joints[i].kind.is_movable() {
            return Err(RobotError::invalid(
                source_name,
                element,
                "a fixed joint cannot mimic another joint",
            ));
        }
        if leader == i || !joints[leader].kind.is_movable() {
            return Err(RobotError::invalid(
                source_name,
                element,
                format!(
                    "<mimic joint={:?}>: the leader must be another movable joint",
                    m.joint
                ),
            ));
        }
        if robot.joints[leader].mimic.is_some() {
            return Err(RobotError::Unsupported {
                source_name: source_name.to_owned(),
                element,
                what: format!("mimic of {:?}, which is itself a mimic joint", m.joint),
            });
        }
        let multiplier = m.multiplier.unwrap_or(1.0);
        let offset = m.offset.unwrap_or(0.0);
        if !multiplier.is_finite() || !offset.is_finite() {
            return Err(RobotError::invalid(
                source_name,
                element,
                format!("<mimic> multiplier {multiplier} / offset {offset} is not finite"),
            ));
        }
        joints[i].mimic = Some(Mimic {
            leader,
            multiplier,
            offset,
        });
    }

    // exactly one root, and every link reachable from it (no cycle)
    let roots: Vec<usize> = (0..links.len())
        .filter(|&l| links[l].parent_joint.is_none())
        .collect();
    let root_link =
        match roots.as_slice() {
            [r] => *r,
            [] => return Err(RobotError::invalid(
                source_name,
                format!("robot {:?}", robot.name),
                "every link has a parent joint, so the joints form a cycle: a URDF must be a tree",
            )),
            several => {
                return Err(RobotError::invalid(
                    source_name,
                    format!("robot {:?}", robot.name),
                    format!(
                        "has {} root links ({}), expected one: a URDF must be one connected tree",
                        several.len(),
                        several
                            .iter()
                            .map(|&l| format!("{:?}", links[l].name))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ))
            }
        };
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); links.len()];
    for j in &joints {
        children[j.parent_link].push(j.child_link);
    }
    let mut reached = vec![false; links.len()];
    let mut stack = vec![root_link];
    while let Some(l) = stack.pop() {
        if !reached[l] {
            reached[l] = true;
            stack.extend(children[l].iter().copied());
        }
    }
    if let Some(l) = reached.iter().position(|r| !r) {
        return Err(RobotError::invalid(
            source_name,
            format!("link {:?}", links[l].name),
            "is not reachable from the root link: its joints form a cycle (a URDF must be a tree)",
        ));
    }

    let movable: Vec<usize> = (0..joints.len())
        .filter(|&j| joints[j].kind.is_movable())
        .collect();
    let actuated: Vec<usize> = movable
        .iter()
        .copied()
        .filter(|&j| joints[j].mimic.is_none())
        .collect();
    let kin = KinTree::new(&joints, links.len(), root_link, &movable);
    Ok(RobotModel {
        name: robot.name.clone(),
        source_name: source_name.to_owned(),
        links,
        joints,
        root_link,
        movable,
        actuated,
        link_index,
        joint_index,
        kin,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn minimal(joints: &str, links: &str) -> String {
        format!("<?xml version=\"1.0\"?>\n<robot name=\"t\">\n{links}\n{joints}\n</robot>\n")
    }

    #[test]
    fn binds_the_drake_prefix_only_when_undeclared() {
        let text = "<robot name=\"r\">\n<link name=\"a\"/><drake:x/>\n<joint name=\"j\" type=\"fixed\"><limit drake:acceleration=\"2\"/></joint></robot>";
        let bound = bind_unbound_prefixes(text).unwrap();
        assert!(bound.starts_with("<robot xmlns:drake=\"http://drake.mit.edu\" name=\"r\">\n"));
        assert_eq!(bound.lines().count(), text.lines().count());
        let declared = "<robot xmlns:drake=\"http://drake.mit.edu\" name=\"r\"><drake:x/></robot>";
        assert!(matches!(
            bind_unbound_prefixes(declared).unwrap(),
            Cow::Borrowed(_)
        ));
    }

    #[test]
    fn ignores_prefixes_in_comments_and_attribute_values() {
        let text = "<!-- <robot a:b=\"1\"> --><robot name=\"r\" note=\"x y:z=1\"><link name=\"a\"/></robot>";
        assert!(matches!(
            bind_unbound_prefixes(text).unwrap(),
            Cow::Borrowed(_)
        ));
        assert!(bind_unbound_prefixes("<!-- <robot> --><other/>").is_err());
    }

    #[test]
    fn continuous_joint_without_limit_is_unlimited() {
        let text = minimal(
            "<joint name=\"w\" type=\"continuous\"><parent link=\"a\"/><child link=\"b\"/><axis xyz=\"0 1 0\"/></joint>",
            "<link name=\"a\"/><link name=\"b\"/>",
        );
        let m = parse(&text, "t.urdf").unwrap();
        let j = &m.joints()[0];
        assert_eq!(j.kind, JointKind::Continuous);
        assert_eq!(j.limits, JointLimits::default());
        assert!(j.limits.contains(1e6));
    }

    #[test]
    fn revolute_without_limit_is_refused() {
        let text = minimal(
            "<joint name=\"r\" type=\"revolute\"><parent link=\"a\"/><child link=\"b\"/></joint>",
            "<link name=\"a\"/><link name=\"b\"/>",
        );
        let e = parse(&text, "t.urdf").unwrap_err().to_string();
        assert!(
            e.contains("t.urdf") && e.contains("joint \"r\"") && e.contains("<limit"),
            "{e}"
        );
    }

    #[test]
    fn not_a_tree_is_refused_with_the_link_named() {
        let two_parents = minimal(
            "<joint name=\"j1\" type=\"fixed\"><parent link=\"a\"/><child link=\"c\"/></joint>\
             <joint name=\"j2\" type=\"fixed\"><parent link=\"b\"/><child link=\"c\"/></joint>",
            "<link name=\"a\"/><link name=\"b\"/><link name=\"c\"/>",
        );
        let e = parse(&two_parents, "t.urdf").unwrap_err().to_string();
        assert!(
            e.contains("joint \"j2\"") && e.contains("\"c\"") && e.contains("tree"),
            "{e}"
        );

        let cycle = minimal(
            "<joint name=\"j1\" type=\"fixed\"><parent link=\"a\"/><child link=\"b\"/></joint>\
             <joint name=\"j2\" type=\"fixed\"><parent link=\"b\"/><child link=\"c\"/></joint>\
             <joint name=\"j3\" type=\"fixed\"><parent link=\"c\"/><child link=\"b\"/></joint>",
            "<link name=\"a\"/><link name=\"b\"/><link name=\"c\"/>",
        );
        let e = parse(&cycle, "t.urdf").unwrap_err().to_string();
        assert!(e.contains("tree"), "{e}");

        let two_roots = minimal(
            "<joint name=\"j1\" type=\"fixed\"><parent link=\"a\"/><child link=\"b\"/></joint>",
            "<link name=\"a\"/><link name=\"b\"/><link name=\"z\"/>",
        );
        let e = parse(&two_roots, "t.urdf").unwrap_err().to_string();
        assert!(e.contains("2 root links") && e.contains("\"z\""), "{e}");
    }

    #[test]
    fn duplicate_and_missing_names_are_refused() {
        let dup = minimal("", "<link name=\"a\"/><link name=\"a\"/>");
        let e = parse(&dup, "t.urdf").unwrap_err().to_string();
        assert!(e.contains("link \"a\"") && e.contains("twice"), "{e}");

        let missing_parent = minimal(
            "<joint name=\"j\" type=\"fixed\"><parent link=\"nope\"/><child link=\"a\"/></joint>",
            "<link name=\"a\"/>",
        );
        let e = parse(&missing_parent, "t.urdf").unwrap_err().to_string();
        assert!(e.contains("joint \"j\"") && e.contains("\"nope\""), "{e}");

        let missing_leader = minimal(
            "<joint name=\"j\" type=\"prismatic\"><parent link=\"a\"/><child link=\"b\"/>\
             <limit lower=\"0\" upper=\"1\" velocity=\"1\" effort=\"1\"/><mimic joint=\"ghost\"/></joint>",
            "<link name=\"a\"/><link name=\"b\"/>",
        );
        let e = parse(&missing_leader, "t.urdf").unwrap_err().to_string();
        assert!(e.contains("\"ghost\""), "{e}");
    }

    #[test]
    fn not_xml_and_not_urdf_are_parse_errors() {
        let e = parse("this is not xml", "x.urdf").unwrap_err();
        assert!(matches!(e, RobotError::Parse { .. }), "{e}");
        let e = parse("<robot name=\"r\"><link name=\"a\">", "x.urdf").unwrap_err();
        assert!(matches!(e, RobotError::Parse { .. }), "{e}");
    }

    #[test]
    fn nan_in_an_origin_is_refused() {
        let text = minimal(
            "<joint name=\"j\" type=\"fixed\"><parent link=\"a\"/><child link=\"b\"/><origin xyz=\"0 NaN 0\"/></joint>",
            "<link name=\"a\"/><link name=\"b\"/>",
        );
        let e = parse(&text, "t.urdf").unwrap_err().to_string();
        assert!(e.contains("joint \"j\"") && e.contains("not finite"), "{e}");
    }

    #[test]
    fn floating_joint_is_unsupported() {
        let text = minimal(
            "<joint name=\"f\" type=\"floating\"><parent link=\"a\"/><child link=\"b\"/></joint>",
            "<link name=\"a\"/><link name=\"b\"/>",
        );
        let e = parse(&text, "t.urdf").unwrap_err();
        assert!(matches!(e, RobotError::Unsupported { .. }), "{e}");
    }

    #[test]
    fn missing_file_names_the_path() {
        let e = read(Path::new("/nonexistent/robot.urdf"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/robot.urdf"), "{e}");
    }
}
