//! Hand-made models for the musculoskeletal unit tests.

use std::path::Path;

use crate::io::osim::parse_osim;
use crate::ms::model::Model;

/// The coordinates of [`free_box`]'s free joint, in order.
pub const FREE_BOX_COORDINATES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];

/// A 10 kg box (inertia 0.1 kg·m² about each axis) on a free joint to ground, its centre of
/// mass at `com` in its frame.
pub fn free_box(com: [f64; 3]) -> Model {
    let c: String = FREE_BOX_COORDINATES
        .iter()
        .map(|n| format!("<Coordinate name=\"{n}\"><default_value>0</default_value></Coordinate>"))
        .collect();
    let text = format!(
        r#"<OpenSimDocument Version="40000"><Model name="m"><Ground name="ground"/>
        <BodySet><objects><Body name="box"><mass>10</mass>
        <mass_center>{} {} {}</mass_center><inertia>0.1 0.1 0.1 0 0 0</inertia></Body>
        </objects></BodySet><JointSet><objects><FreeJoint name="free">
        <socket_parent_frame>/ground</socket_parent_frame>
        <socket_child_frame>/bodyset/box</socket_child_frame>
        <coordinates>{c}</coordinates></FreeJoint></objects></JointSet></Model>
        </OpenSimDocument>"#,
        com[0], com[1], com[2]
    );
    parse_osim(Path::new("box.osim"), &text).unwrap()
}
