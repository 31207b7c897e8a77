//! A [`SpatialChain`] from a URDF robot description (parsed by `urdf-rs`): the joints on the
//! path from the root link to a named tip link, with every link hung from that path by fixed
//! joints lumped into the moving body it rides on, and the tip's frame as the tool.
//!
//! Refused with a reason: text that is not URDF, no single root, an unknown tip, a moving joint
//! that branches off the path (the chain would not be serial), a joint type other than
//! revolute, continuous or fixed, a count of moving joints other than the model's N, and any
//! non-finite number, negative mass, zero axis or inertia that is not positive semi-definite.

use super::chain::{Body, RevoluteJoint, SpatialChain};
use crate::arm::Friction;
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::collections::HashMap;

/// Why a URDF description cannot be the chain asked for.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UrdfError {
    #[error("not a URDF robot description: {0}")]
    Parse(String),
    #[error(
        "the description has {0} root links (links that are no joint's child); a fixed-base chain needs exactly one"
    )]
    Roots(usize),
    #[error("no link named {0:?}")]
    UnknownLink(String),
    #[error("joint {joint:?} is {kind}: only revolute, continuous and fixed joints are supported")]
    JointType { joint: String, kind: String },
    #[error("joint {0:?} moves a branch off the path to the tip: only serial chains are supported")]
    Branch(String),
    #[error("the path to {tip:?} has {found} moving joints; this model needs {wanted}")]
    JointCount { tip: String, found: usize, wanted: usize },
    #[error("{0}")]
    Invalid(String),
}

/// A chain read from URDF, with the names of its joints in order.
#[derive(Clone, Debug, PartialEq)]
pub struct UrdfChain<const N: usize> {
    pub chain: SpatialChain<N>,
    pub joint_names: Vec<String>,
    pub robot: String,
}

fn pose(p: &urdf_rs::Pose) -> (Matrix3<f64>, Vector3<f64>) {
    let [r, pi, y] = p.rpy.0;
    // URDF's rpy: fixed axes, R = Rz(yaw) Ry(pitch) Rx(roll).
    (*Rotation3::from_euler_angles(r, pi, y).matrix(), Vector3::from(p.xyz.0))
}

/// A joint's origin, its numbers checked.
fn origin_of(j: &urdf_rs::Joint) -> Result<(Matrix3<f64>, Vector3<f64>), UrdfError> {
    finite(&format!("joint {:?}'s origin", j.name), &j.origin.xyz.0)?;
    finite(&format!("joint {:?}'s origin", j.name), &j.origin.rpy.0)?;
    Ok(pose(&j.origin))
}

fn finite(what: &str, values: &[f64]) -> Result<(), UrdfError> {
    match values.iter().all(|v| v.is_finite()) {
        true => Ok(()),
        false => Err(UrdfError::Invalid(format!("{what}: a number is not finite"))),
    }
}

fn body_of(link: &urdf_rs::Link) -> Result<Body, UrdfError> {
    let i = &link.inertial;
    let what = format!("link {:?}'s inertial", link.name);
    finite(
        &what,
        &[i.mass.value, i.inertia.ixx, i.inertia.ixy, i.inertia.ixz, i.inertia.iyy, i.inertia.iyz, i.inertia.izz],
    )?;
    finite(&what, &i.origin.xyz.0)?;
    finite(&what, &i.origin.rpy.0)?;
    if i.mass.value < 0.0 {
        return Err(UrdfError::Invalid(format!("{what}: negative mass {}", i.mass.value)));
    }
    let t = &i.inertia;
    let inertia = Matrix3::new(t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz);
    let smallest = inertia.symmetric_eigenvalues().min();
    if smallest < -1e-12 * (1.0 + inertia.norm()) {
        return Err(UrdfError::Invalid(format!(
            "{what}: the inertia is not positive semi-definite (eigenvalue {smallest:e})"
        )));
    }
    let (rot, pos) = pose(&i.origin);
    Ok(Body { mass: i.mass.value, com: Vector3::zeros(), inertia }.moved(&rot, &pos))
}

/// `start`'s body with everything hung from it by fixed joints off the path, in `start`'s frame.
fn lumped_body(
    links: &HashMap<&str, &urdf_rs::Link>,
    children: &HashMap<&str, Vec<&urdf_rs::Joint>>,
    on_path: &std::collections::HashSet<&str>,
    start: &str,
) -> Result<Body, UrdfError> {
    // (link, its pose in `start`'s frame)
    let mut stack = vec![(start, Matrix3::identity(), Vector3::zeros())];
    let mut body = Body::none();
    let mut seen = 0usize;
    while let Some((name, rot, pos)) = stack.pop() {
        seen += 1;
        if seen > links.len() {
            return Err(UrdfError::Invalid("the joints form a loop".into()));
        }
        body = body.joined(&body_of(links[name])?.moved(&rot, &pos));
        for j in children.get(name).into_iter().flatten() {
            if on_path.contains(j.name.as_str()) {
                continue;
            }
            match j.joint_type {
                urdf_rs::JointType::Fixed => {
                    let (r, p) = origin_of(j)?;
                    stack.push((j.child.link.as_str(), rot * r, rot * p + pos));
                }
                _ => return Err(UrdfError::Branch(j.name.clone())),
            }
        }
    }
    Ok(body)
}

/// The chain from `robot`'s root link to `tip`, with gravity `gravity` (base frame). A joint's
/// `<dynamics damping friction>` is its viscous (N·m·s/rad) and Coulomb (N·m) friction.
pub fn chain_from_urdf<const N: usize>(text: &str, tip: &str, gravity: [f64; 3]) -> Result<UrdfChain<N>, UrdfError> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| UrdfError::Parse(e.to_string()))?;
    let links: HashMap<&str, &urdf_rs::Link> = robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    for j in &robot.joints {
        for l in [&j.parent.link, &j.child.link] {
            if !links.contains_key(l.as_str()) {
                return Err(UrdfError::UnknownLink(l.clone()));
            }
        }
    }
    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    for j in &robot.joints {
        if parent_joint.insert(j.child.link.as_str(), j).is_some() {
            return Err(UrdfError::Invalid(format!("link {:?} is the child of two joints", j.child.link)));
        }
    }
    let roots: Vec<&str> =
        robot.links.iter().map(|l| l.name.as_str()).filter(|l| !parent_joint.contains_key(l)).collect();
    if roots.len() != 1 {
        return Err(UrdfError::Roots(roots.len()));
    }
    if !links.contains_key(tip) {
        return Err(UrdfError::UnknownLink(tip.to_string()));
    }
    // The path, root to tip, as joints.
    let mut path = Vec::new();
    let mut at = tip;
    while let Some(j) = parent_joint.get(at) {
        if path.len() > robot.joints.len() {
            return Err(UrdfError::Invalid("the joints form a loop".into()));
        }
        path.push(*j);
        at = j.parent.link.as_str();
    }
    path.reverse();
    let on_path: std::collections::HashSet<&str> = path.iter().map(|j| j.name.as_str()).collect();

    let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
    for j in &robot.joints {
        children.entry(j.parent.link.as_str()).or_default().push(j);
    }
    let lumped = |start: &str| lumped_body(&links, &children, &on_path, start);

    let mut joints: Vec<RevoluteJoint> = Vec::new();
    let mut names = Vec::new();
    let (mut viscous, mut coulomb) = (Vec::new(), Vec::new());
    // The pose of the current link in the frame of the last moving link (or the base).
    let (mut rot, mut pos) = (Matrix3::identity(), Vector3::zeros());
    for j in &path {
        let (r, p) = origin_of(j)?;
        match j.joint_type {
            urdf_rs::JointType::Fixed => {
                pos += rot * p;
                rot *= r;
                // The fixed child's mass rides on the last moving link (the base's is ignored).
                if let Some(last) = joints.last_mut() {
                    last.body = last.body.joined(&lumped(&j.child.link)?.moved(&rot, &pos));
                }
            }
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                let axis = Vector3::from(j.axis.xyz.0);
                finite(&format!("joint {:?}'s axis", j.name), axis.as_slice())?;
                if axis.norm() < 1e-9 {
                    return Err(UrdfError::Invalid(format!("joint {:?} has a zero axis", j.name)));
                }
                let limits = match j.joint_type {
                    urdf_rs::JointType::Revolute => (j.limit.lower, j.limit.upper),
                    _ => (f64::NEG_INFINITY, f64::INFINITY),
                };
                if limits.0.is_nan() || limits.1.is_nan() || limits.0 > limits.1 {
                    return Err(UrdfError::Invalid(format!(
                        "joint {:?}: limits {} … {} are not a range",
                        j.name, limits.0, limits.1
                    )));
                }
                joints.push(RevoluteJoint {
                    origin_rot: rot * r,
                    origin_pos: rot * p + pos,
                    axis: axis.normalize(),
                    body: lumped(&j.child.link)?,
                    limits,
                });
                names.push(j.name.clone());
                let (damping, friction) = j.dynamics.as_ref().map_or((0.0, 0.0), |d| (d.damping, d.friction));
                if !(damping.is_finite() && friction.is_finite() && damping >= 0.0 && friction >= 0.0) {
                    return Err(UrdfError::Invalid(format!(
                        "joint {:?}: damping {damping} and friction {friction} must be finite and not negative",
                        j.name
                    )));
                }
                viscous.push(damping);
                coulomb.push(friction);
                (rot, pos) = (Matrix3::identity(), Vector3::zeros());
            }
            ref other => {
                return Err(UrdfError::JointType { joint: j.name.clone(), kind: format!("{other:?}").to_lowercase() })
            }
        }
    }
    if joints.len() != N {
        return Err(UrdfError::JointCount { tip: tip.to_string(), found: joints.len(), wanted: N });
    }
    finite("gravity", &gravity)?;
    let joints: [RevoluteJoint; N] = joints.try_into().expect("N joints, counted above");
    Ok(UrdfChain {
        chain: SpatialChain {
            joints,
            tool_rot: rot,
            tool_pos: pos,
            gravity: Vector3::from(gravity),
            friction: Friction {
                viscous: viscous.try_into().expect("one a joint"),
                coulomb: coulomb.try_into().expect("one a joint"),
            },
        },
        joint_names: names,
        robot: robot.name,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SVector;

    fn two_link(extra_joint: &str, extra_link: &str, second_type: &str, mass2: &str, ixx2: &str) -> String {
        format!(
            r#"<robot name="t">
  <link name="base"/>
  <link name="a"><inertial><origin xyz="0.1 0 0"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="b"><inertial><origin xyz="0.1 0 0"/><mass value="{mass2}"/><inertia ixx="{ixx2}" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="tip"/>
  {extra_link}
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="{second_type}"><parent link="a"/><child link="b"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="tool" type="fixed"><parent link="b"/><child link="tip"/><origin xyz="0.2 0 0"/></joint>
  {extra_joint}
</robot>"#
        )
    }

    fn ok() -> String {
        two_link("", "", "revolute", "0.5", "0.01")
    }

    #[test]
    fn a_two_link_chain_reads_with_its_tool_limits_and_bodies() {
        let c = chain_from_urdf::<2>(&ok(), "tip", [0.0, 0.0, -9.81]).unwrap();
        assert_eq!(c.joint_names, ["j1", "j2"]);
        assert_eq!(c.chain.joints[1].limits, (-2.0, 2.0));
        assert_eq!(c.chain.tool_pos, Vector3::new(0.2, 0.0, 0.0));
        let x = c.chain.tool_position(&SVector::<f64, 2>::zeros());
        assert!((x - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-15);
        assert_eq!(c.chain.joints[1].body.mass, 0.5);
        assert_eq!(c.chain.friction.viscous, [0.0, 0.0]);
        let damped =
            ok().replace(r#"<axis xyz="0 1 0"/>"#, r#"<axis xyz="0 1 0"/><dynamics damping="0.3" friction="0.05"/>"#);
        let c = chain_from_urdf::<2>(&damped, "tip", [0.0; 3]).unwrap();
        assert_eq!((c.chain.friction.viscous, c.chain.friction.coulomb), ([0.0, 0.3], [0.0, 0.05]));
        let bad = ok().replace(r#"<axis xyz="0 1 0"/>"#, r#"<axis xyz="0 1 0"/><dynamics damping="-1"/>"#);
        assert!(
            matches!(chain_from_urdf::<2>(&bad, "tip", [0.0; 3]), Err(UrdfError::Invalid(why)) if why.contains("damping"))
        );
    }

    /// A mass hung by a fixed joint moves with its link: the chain is the one with that mass
    /// merged into the link's body.
    #[test]
    fn fixed_children_are_lumped_into_the_link_they_ride_on() {
        let camera = r#"<link name="cam"><inertial><origin xyz="0 0 0"/><mass value="0.5"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>"#;
        let mount = r#"<joint name="cam_mount" type="fixed"><parent link="b"/><child link="cam"/><origin xyz="0.1 0.05 0"/></joint>"#;
        let with = chain_from_urdf::<2>(&two_link(mount, camera, "revolute", "0.5", "0.01"), "tip", [0.0; 3]).unwrap();
        let without = chain_from_urdf::<2>(&ok(), "tip", [0.0; 3]).unwrap();
        let b = with.chain.joints[1].body;
        assert!((b.mass - 1.0).abs() < 1e-15);
        // Both 0.5 kg bodies sit at x = 0.1, y = 0 and y = 0.05: the centre is between them.
        assert!((b.com - Vector3::new(0.1, 0.025, 0.0)).norm() < 1e-15, "{}", b.com);
        let q = SVector::<f64, 2>::new(0.3, -0.7);
        assert!(with.chain.mass_matrix_generic(&q)[(0, 0)] > without.chain.mass_matrix_generic(&q)[(0, 0)]);
    }

    proptest::proptest! {
        /// A damaged description is read or refused, never a panic, and what is read has
        /// finite dynamics.
        #[test]
        fn a_damaged_description_is_read_or_refused(cuts in proptest::collection::vec((0usize..4000, 0u8..128), 1..6)) {
            let mut bytes = crate::spatial::models::WAM4_URDF.as_bytes().to_vec();
            for (at, b) in cuts {
                let i = at % bytes.len();
                bytes[i] = b;
            }
            let text = String::from_utf8_lossy(&bytes);
            if let Ok(c) = chain_from_urdf::<4>(&text, "wam/tool", [0.0, 0.0, -9.81]) {
                let q = SVector::<f64, 4>::new(0.1, -0.4, 0.3, 1.2);
                let m = c.chain.mass_matrix_generic(&q);
                proptest::prop_assert!(m.iter().all(|v| v.is_finite()));
            }
        }
    }

    #[test]
    fn bad_descriptions_are_refused_with_a_reason() {
        let err = |text: &str, tip: &str| chain_from_urdf::<2>(text, tip, [0.0; 3]).unwrap_err();
        assert!(matches!(err("<robot", "tip"), UrdfError::Parse(_)));
        assert_eq!(err(&ok(), "nope"), UrdfError::UnknownLink("nope".into()));
        assert!(
            matches!(err(&two_link("", "", "prismatic", "0.5", "0.01"), "tip"), UrdfError::JointType { joint, kind } if joint == "j2" && kind == "prismatic")
        );
        assert!(matches!(
            chain_from_urdf::<3>(&ok(), "tip", [0.0; 3]).unwrap_err(),
            UrdfError::JointCount { found: 2, wanted: 3, .. }
        ));
        let arm = r#"<link name="side"/>"#;
        let branch = r#"<joint name="side_j" type="revolute"><parent link="a"/><child link="side"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#;
        assert_eq!(err(&two_link(branch, arm, "revolute", "0.5", "0.01"), "tip"), UrdfError::Branch("side_j".into()));
        let orphan = r#"<link name="orphan"/>"#;
        assert_eq!(err(&two_link("", orphan, "revolute", "0.5", "0.01"), "tip"), UrdfError::Roots(2));
        let twice = r#"<link name="x"/><joint name="again" type="fixed"><parent link="x"/><child link="b"/></joint>"#;
        match err(&two_link("", twice, "revolute", "0.5", "0.01"), "tip") {
            UrdfError::Invalid(why) => assert!(why.contains("child of two joints"), "{why}"),
            other => panic!("a link with two parents: {other:?}"),
        }
        let backwards = ok().replace(r#"lower="-2" upper="2""#, r#"lower="2" upper="-2""#);
        match err(&backwards, "tip") {
            UrdfError::Invalid(why) => assert!(why.contains("not a range"), "{why}"),
            other => panic!("limits the wrong way round: {other:?}"),
        }
        for (mass, ixx, says) in [
            ("-1", "0.01", "negative mass"),
            ("0.5", "-0.5", "not positive semi-definite"),
            ("NaN", "0.01", "not finite"),
        ] {
            match err(&two_link("", "", "revolute", mass, ixx), "tip") {
                UrdfError::Invalid(why) => assert!(why.contains(says), "{why}"),
                other => panic!("{mass}/{ixx}: {other:?}"),
            }
        }
    }
}
