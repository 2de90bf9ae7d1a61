//! Collision checking with parry3d-f64: the robot's links (their URDF collision primitives)
//! against each other and against obstacles (the table, located objects), within a safety margin.
//!
//! Self-collision is checked between links that are separated by at least two independent
//! movable joints in the tree: links joined rigidly never move against each other, the two links
//! of one joint touch at that joint by design, and so do two fingers coupled by a mimic joint.
//! Mesh collisions are not checked (the robot layer never opens
//! mesh files); [`CollisionModel::unchecked_links`] lists the links that have only meshes.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use parry3d_f64::bounding_volume::BoundingVolume;
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, SharedShape};

use super::model::{LinkPoses, RobotModel, Shape};

/// An obstacle primitive, centred on its frame.
#[derive(Debug, Clone, PartialEq)]
pub enum ObstacleShape {
    /// Edge lengths along x, y, z (m).
    Box {
        size_m: Vector3<f64>,
    },
    /// Axis along z (m).
    Cylinder {
        radius_m: f64,
        length_m: f64,
    },
    Sphere {
        radius_m: f64,
    },
}

/// An obstacle in the root frame of the model.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    pub name: String,
    pub root_from_shape: Isometry3<f64>,
    pub shape: ObstacleShape,
}

/// The first pair found closer than the margin.
#[derive(Debug, Clone, PartialEq)]
pub struct Contact {
    /// The robot link.
    pub link: String,
    /// The other link, or the obstacle's name.
    pub other: String,
    /// Distance between the two shapes (0 when they overlap) (m).
    pub distance_m: f64,
}

impl std::fmt::Display for Contact {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} and {} are {:.1} mm apart",
            self.link,
            self.other,
            self.distance_m * 1e3
        )
    }
}

#[derive(Debug, Clone)]
struct LinkShapes {
    link: usize,
    shapes: Vec<(Isometry3<f64>, SharedShape)>,
}

/// The collision geometry of a robot.
#[derive(Debug, Clone)]
pub struct CollisionModel {
    names: Vec<String>,
    links: Vec<LinkShapes>,
    /// Pairs of indices into `links` checked for self-collision.
    self_pairs: Vec<(usize, usize)>,
    unchecked: Vec<String>,
}

/// parry's cylinders and capsules have their axis along y; URDF's along z.
fn z_to_y() -> Isometry3<f64> {
    Isometry3::from_parts(
        nalgebra::Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
    )
}

fn shared(shape: &Shape) -> Option<(Isometry3<f64>, SharedShape)> {
    match shape {
        Shape::Box { size_m } => Some((
            Isometry3::identity(),
            SharedShape::new(Cuboid::new(size_m / 2.0)),
        )),
        Shape::Cylinder { radius_m, length_m } => Some((
            z_to_y(),
            SharedShape::new(Cylinder::new(length_m / 2.0, *radius_m)),
        )),
        Shape::Capsule { radius_m, length_m } => Some((
            Isometry3::identity(),
            SharedShape::new(Capsule::new_z(length_m / 2.0, *radius_m)),
        )),
        Shape::Sphere { radius_m } => Some((
            Isometry3::identity(),
            SharedShape::new(Ball::new(*radius_m)),
        )),
        Shape::Mesh { .. } => None,
    }
}

fn obstacle_shape(shape: &ObstacleShape) -> (Isometry3<f64>, SharedShape) {
    match shape {
        ObstacleShape::Box { size_m } => (
            Isometry3::identity(),
            SharedShape::new(Cuboid::new(size_m / 2.0)),
        ),
        ObstacleShape::Cylinder { radius_m, length_m } => (
            z_to_y(),
            SharedShape::new(Cylinder::new(length_m / 2.0, *radius_m)),
        ),
        ObstacleShape::Sphere { radius_m } => (
            Isometry3::identity(),
            SharedShape::new(Ball::new(*radius_m)),
        ),
    }
}

/// Distance between two placed shapes if it is below `margin_m` (AABB pre-test first).
fn near(
    pos_a: &Isometry3<f64>,
    a: &SharedShape,
    pos_b: &Isometry3<f64>,
    b: &SharedShape,
    margin_m: f64,
) -> Option<f64> {
    let box_a = a.compute_aabb(pos_a).loosened(margin_m);
    let box_b = b.compute_aabb(pos_b);
    if !box_a.intersects(&box_b) {
        return None;
    }
    match parry3d_f64::query::distance(pos_a, &**a, pos_b, &**b) {
        Ok(d) if d < margin_m => Some(d),
        Ok(_) => None,
        // an unsupported pair (none among these primitives): be conservative
        Err(_) => Some(0.0),
    }
}

impl CollisionModel {
    /// The collision primitives of `model`; `allowed` lists extra link pairs (by name) never
    /// checked against each other.
    pub fn new(
        model: &RobotModel,
        allowed: &[(String, String)],
    ) -> Result<Self, super::RobotError> {
        let mut links = Vec::new();
        let mut unchecked = Vec::new();
        for (i, link) in model.links().iter().enumerate() {
            let shapes: Vec<(Isometry3<f64>, SharedShape)> = link
                .collisions
                .iter()
                .filter_map(|c| shared(&c.shape).map(|(fix, s)| (c.link_from_shape * fix, s)))
                .collect();
            if shapes.is_empty() {
                if !link.collisions.is_empty() {
                    unchecked.push(link.name.clone());
                }
                continue;
            }
            links.push(LinkShapes { link: i, shapes });
        }
        let mut allowed_idx = Vec::new();
        for (a, b) in allowed {
            allowed_idx.push((model.link_index(a)?, model.link_index(b)?));
        }
        let mut self_pairs = Vec::new();
        for a in 0..links.len() {
            for b in a + 1..links.len() {
                let (la, lb) = (links[a].link, links[b].link);
                if allowed_idx.contains(&(la, lb)) || allowed_idx.contains(&(lb, la)) {
                    continue;
                }
                if movable_joints_between(model, la, lb) >= 2 {
                    self_pairs.push((a, b));
                }
            }
        }
        Ok(CollisionModel {
            names: model.links().iter().map(|l| l.name.clone()).collect(),
            links,
            self_pairs,
            unchecked,
        })
    }

    /// Links whose collision geometry is only meshes, so they are not checked.
    pub fn unchecked_links(&self) -> &[String] {
        &self.unchecked
    }

    /// Number of link pairs checked for self-collision.
    pub fn self_pair_count(&self) -> usize {
        self.self_pairs.len()
    }

    /// The first pair closer than `margin_m`: link against link (self-collision), then link
    /// against obstacle, skipping `(link index, obstacle index)` pairs in `ignored` (the fingers
    /// and the object they grasp). `poses` are the model's link poses in the root frame, the
    /// obstacles too.
    pub fn first_contact(
        &self,
        poses: &LinkPoses,
        obstacles: &[Obstacle],
        ignored: &[(usize, usize)],
        margin_m: f64,
    ) -> Option<Contact> {
        fn placed<'s>(
            poses: &LinkPoses,
            ls: &'s LinkShapes,
            k: usize,
        ) -> (Isometry3<f64>, &'s SharedShape) {
            let (fix, s) = &ls.shapes[k];
            (poses.root_from_link[ls.link] * fix, s)
        }
        for &(a, b) in &self.self_pairs {
            let (la, lb) = (&self.links[a], &self.links[b]);
            for i in 0..la.shapes.len() {
                let (pa, sa) = placed(poses, la, i);
                for j in 0..lb.shapes.len() {
                    let (pb, sb) = placed(poses, lb, j);
                    if let Some(d) = near(&pa, sa, &pb, sb, margin_m) {
                        return Some(Contact {
                            link: self.names[la.link].clone(),
                            other: self.names[lb.link].clone(),
                            distance_m: d,
                        });
                    }
                }
            }
        }
        for (o, obstacle) in obstacles.iter().enumerate() {
            let (fix, so) = obstacle_shape(&obstacle.shape);
            let po = obstacle.root_from_shape * fix;
            for ls in &self.links {
                if ignored.contains(&(ls.link, o)) {
                    continue;
                }
                for i in 0..ls.shapes.len() {
                    let (pa, sa) = placed(poses, ls, i);
                    if let Some(d) = near(&pa, sa, &po, &so, margin_m) {
                        return Some(Contact {
                            link: self.names[ls.link].clone(),
                            other: obstacle.name.clone(),
                            distance_m: d,
                        });
                    }
                }
            }
        }
        None
    }
}

/// An object held by the gripper: a primitive fixed to a robot link (the tcp), moving with it.
#[derive(Debug, Clone, PartialEq)]
pub struct AttachedObject {
    pub name: String,
    /// Index of the link it is fixed to.
    pub link: usize,
    pub link_from_shape: Isometry3<f64>,
    pub shape: ObstacleShape,
}

/// What an attached object is near: an obstacle (index into the obstacles) or a robot link
/// (index into the model's links).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttachedNear {
    Obstacle(usize),
    Link(usize),
}

/// Signed distance between two placed shapes (negative: penetration depth) if it is below
/// `horizon_m` (AABB pre-test first).
fn signed_near(
    pos_a: &Isometry3<f64>,
    a: &SharedShape,
    pos_b: &Isometry3<f64>,
    b: &SharedShape,
    horizon_m: f64,
) -> Option<f64> {
    let box_a = a.compute_aabb(pos_a).loosened(horizon_m);
    if !box_a.intersects(&b.compute_aabb(pos_b)) {
        return None;
    }
    match parry3d_f64::query::contact(pos_a, &**a, pos_b, &**b, horizon_m) {
        Ok(Some(c)) => Some(c.dist),
        Ok(None) => None,
        // an unsupported pair (none among these primitives): be conservative
        Err(_) => Some(0.0),
    }
}

impl CollisionModel {
    /// Signed distances (m, negative when overlapping) below `horizon_m` between `attached` (at
    /// its link's pose in `poses`) and each obstacle not in `skip_obstacles` and each robot link
    /// not in `skip_links`; for a link with several shapes, the smallest.
    pub fn attached_near(
        &self,
        poses: &LinkPoses,
        attached: &AttachedObject,
        obstacles: &[Obstacle],
        skip_obstacles: &[usize],
        skip_links: &[usize],
        horizon_m: f64,
    ) -> Vec<(AttachedNear, f64)> {
        let (fix, held) = obstacle_shape(&attached.shape);
        let Some(root_from_link) = poses.root_from_link.get(attached.link) else {
            return Vec::new();
        };
        let p_held = root_from_link * attached.link_from_shape * fix;
        let mut found = Vec::new();
        for (o, obstacle) in obstacles.iter().enumerate() {
            if skip_obstacles.contains(&o) {
                continue;
            }
            let (ofix, so) = obstacle_shape(&obstacle.shape);
            let po = obstacle.root_from_shape * ofix;
            if let Some(d) = signed_near(&p_held, &held, &po, &so, horizon_m) {
                found.push((AttachedNear::Obstacle(o), d));
            }
        }
        for ls in &self.links {
            if skip_links.contains(&ls.link) {
                continue;
            }
            let nearest = ls
                .shapes
                .iter()
                .filter_map(|(sfix, s)| {
                    signed_near(
                        &p_held,
                        &held,
                        &(poses.root_from_link[ls.link] * sfix),
                        s,
                        horizon_m,
                    )
                })
                .reduce(f64::min);
            if let Some(d) = nearest {
                found.push((AttachedNear::Link(ls.link), d));
            }
        }
        found
    }

    /// The name of what an [`AttachedNear`] points at.
    pub fn near_name<'o>(&'o self, near: AttachedNear, obstacles: &'o [Obstacle]) -> &'o str {
        match near {
            AttachedNear::Obstacle(o) => obstacles.get(o).map_or("?", |x| x.name.as_str()),
            AttachedNear::Link(l) => self.names.get(l).map_or("?", |x| x.as_str()),
        }
    }
}

/// The links that move rigidly with `link` (no movable joint between them), `link` included.
pub fn rigidly_attached_links(model: &RobotModel, link: usize) -> Vec<usize> {
    (0..model.links().len())
        .filter(|&l| movable_joints_between(model, l, link) == 0)
        .collect()
}

/// Number of independent movable joints on the tree path between links `a` and `b`: a joint that
/// mimics another joint of the same path does not count (two fingers of one gripper move
/// together and touch when closed by design).
fn movable_joints_between(model: &RobotModel, a: usize, b: usize) -> usize {
    let pa = model.path_from_root(a);
    let pb = model.path_from_root(b);
    let common = pa.iter().zip(&pb).take_while(|(x, y)| x == y).count();
    let movable = |path: &[usize]| -> Vec<usize> {
        path[common.min(path.len())..]
            .iter()
            .filter_map(|&l| model.links()[l].parent_joint)
            .filter(|&j| model.joints()[j].kind.is_movable())
            .collect()
    };
    let mut joints = movable(&pa);
    joints.extend(movable(&pb));
    let coupled = |j: usize| {
        model.joints()[j]
            .mimic
            .is_some_and(|m| joints.contains(&m.leader))
    };
    joints.iter().filter(|&&j| !coupled(j)).count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::urdf;
    use nalgebra::Translation3;
    use std::f64::consts::FRAC_PI_2;

    fn mm() -> RobotModel {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robot/mobile_manipulator.urdf");
        urdf::read(&path).unwrap()
    }

    fn home(m: &RobotModel) -> Vec<f64> {
        // arm folded up over the base: pan 0, lift -90, elbow 90, wrist1 -90, wrist2 -90, wrist3 0
        let mut q = vec![0.0; m.actuated_joints().len()];
        for (name, v) in [
            ("shoulder_lift_joint", -FRAC_PI_2),
            ("elbow_joint", FRAC_PI_2),
            ("wrist_1_joint", -FRAC_PI_2),
            ("wrist_2_joint", -FRAC_PI_2),
        ] {
            let j = m.joint_index(name).unwrap();
            let slot = m.actuated_joints().iter().position(|&a| a == j).unwrap();
            q[slot] = v;
        }
        q
    }

    #[test]
    fn home_pose_is_free_and_all_links_are_primitives() {
        let m = mm();
        let c = CollisionModel::new(&m, &[]).unwrap();
        assert!(c.unchecked_links().is_empty());
        assert!(c.self_pair_count() > 20);
        let poses = m.link_poses(&home(&m)).unwrap();
        assert_eq!(c.first_contact(&poses, &[], &[], 0.005), None);
    }

    #[test]
    fn arm_folded_into_the_base_collides() {
        let m = mm();
        let c = CollisionModel::new(&m, &[]).unwrap();
        let mut q = home(&m);
        // shoulder lift down by 100 degrees from horizontal: the upper arm into the chassis
        let j = m.joint_index("shoulder_lift_joint").unwrap();
        let slot = m.actuated_joints().iter().position(|&a| a == j).unwrap();
        q[slot] = 1.75;
        let poses = m.link_poses(&q).unwrap();
        let contact = c.first_contact(&poses, &[], &[], 0.005).unwrap();
        assert!(
            contact.link.starts_with("ur_") || contact.other.starts_with("ur_"),
            "{contact}"
        );
    }

    #[test]
    fn obstacle_at_the_tcp_is_found_and_can_be_ignored() {
        let m = mm();
        let c = CollisionModel::new(&m, &[]).unwrap();
        let poses = m.link_poses(&home(&m)).unwrap();
        let tcp = poses.root_from_link[m.link_index("tcp").unwrap()];
        let object = Obstacle {
            name: "object".into(),
            root_from_shape: Isometry3::from_parts(
                Translation3::from(tcp.translation.vector),
                UnitQuaternion::identity(),
            ),
            shape: ObstacleShape::Sphere { radius_m: 0.01 },
        };
        let contact = c.first_contact(&poses, std::slice::from_ref(&object), &[], 0.005);
        // fingers closed at the tcp: the sphere touches them
        assert!(contact.is_some());
        let fingers: Vec<(usize, usize)> =
            ["gripper_left_finger_link", "gripper_right_finger_link"]
                .iter()
                .map(|n| (m.link_index(n).unwrap(), 0))
                .collect();
        assert_eq!(
            c.first_contact(&poses, std::slice::from_ref(&object), &fingers, 0.005),
            None
        );
        // far away: free
        let mut far = object.clone();
        far.root_from_shape = Isometry3::translation(5.0, 0.0, 0.0);
        assert_eq!(c.first_contact(&poses, &[far], &[], 0.005), None);
    }

    #[test]
    fn an_object_held_at_the_tcp_resting_on_a_table_then_pushed_into_it() {
        let m = mm();
        let c = CollisionModel::new(&m, &[]).unwrap();
        let poses = m.link_poses(&home(&m)).unwrap();
        let tcp = m.link_index("tcp").unwrap();
        let root_from_tcp = poses.root_from_link[tcp];
        // a 4 cm cube at the tcp; a table whose top is the cube's bottom (in the root frame)
        let held = AttachedObject {
            name: "held".into(),
            link: tcp,
            link_from_shape: Isometry3::from_parts(
                Translation3::identity(),
                root_from_tcp.rotation.inverse(),
            ),
            shape: ObstacleShape::Box {
                size_m: Vector3::new(0.04, 0.04, 0.04),
            },
        };
        let table_at = |top_z: f64| Obstacle {
            name: "table".into(),
            root_from_shape: Isometry3::translation(
                root_from_tcp.translation.x,
                root_from_tcp.translation.y,
                top_z - 0.01,
            ),
            shape: ObstacleShape::Box {
                size_m: Vector3::new(0.3, 0.3, 0.02),
            },
        };
        let skip = rigidly_attached_links(&m, tcp);
        assert!(skip.contains(&m.link_index("tool0").unwrap()));
        let mut skip_all = skip.clone();
        skip_all.extend((0..m.links().len()).filter(|l| !skip.contains(l)));
        let z = root_from_tcp.translation.z;
        let resting = c.attached_near(&poses, &held, &[table_at(z - 0.02)], &[], &skip_all, 0.005);
        assert_eq!(resting.len(), 1);
        assert!(resting[0].1.abs() < 1e-9, "{resting:?}");
        // table top 3 mm above the cube's bottom: 3 mm of penetration
        let sunk = c.attached_near(&poses, &held, &[table_at(z - 0.017)], &[], &skip_all, 0.005);
        assert_eq!(sunk[0].0, AttachedNear::Obstacle(0));
        assert!((sunk[0].1 + 0.003).abs() < 1e-6, "{sunk:?}");
        // 1 cm below: out of the 5 mm horizon
        assert!(c
            .attached_near(&poses, &held, &[table_at(z - 0.03)], &[], &skip_all, 0.005)
            .is_empty());
    }

    #[test]
    fn distance_matches_geometry_for_a_box_and_a_sphere() {
        // a 2 cm sphere 5 cm above a table top: distance 3 cm
        let table = SharedShape::new(Cuboid::new(Vector3::new(0.5, 0.5, 0.01)));
        let ball = SharedShape::new(Ball::new(0.02));
        let d = near(
            &Isometry3::translation(0.0, 0.0, 0.06),
            &ball,
            &Isometry3::identity(),
            &table,
            0.1,
        )
        .unwrap();
        assert!((d - 0.03).abs() < 1e-9, "{d}");
    }
}
