//! Nodes know their coordinates: node kinds with their own coordinate counts
//! and per-node coordinate addresses, and the builder's checks of what does
//! not fit a node (a planar swing on shifted addresses is in
//! `engine_core_physics`).

use flexplant::engine::element::ElementKind;
use flexplant::engine::model::{BeamProps, DefClass, MechanismBuilder, ModelError, NodeKind};

#[test]
fn node_coordinates_follow_the_address_array() {
    let mut b = MechanismBuilder::new();
    let p = b.node("p", 1.0, 2.0, 0.5);
    let s = b.point_node("s", [3.0, -4.0, 5.0]);
    let q = b.node("q", 0.0, 0.0, 0.0);
    b.fix(p, true, true, true);
    b.fix_coords(s, &[true, true, true]);
    b.fix(q, true, true, true);
    let m = b.build().unwrap();
    assert_eq!(m.n_nodes(), 3);
    assert_eq!(m.node_kind(s), NodeKind::SpatialPoint);
    assert_eq!(m.node_coords(p), 0..3);
    assert_eq!(m.node_coords(s), 3..6);
    assert_eq!(m.node_coords(q), 6..9);
    assert_eq!(m.node_position(p), [Some(0), Some(1), None]);
    assert_eq!(m.node_position(s), [Some(3), Some(4), Some(5)]);
    assert_eq!(m.initial_coords()[5], 5.0);
    assert_eq!(m.coordinate_name(2), (p, "phi"));
    assert_eq!(m.coordinate_name(5), (s, "z"));
    assert_eq!(m.coordinate_name(6), (q, "x"));
    // the length scale sees z
    assert_eq!(m.length_scale(), 5.0);
    assert_eq!(NodeKind::SpatialRigid.n_coords(), 7);
    assert_eq!(NodeKind::SpatialRigid.coord_names()[3], "lambda0");
}

#[test]
fn builder_rejects_what_does_not_fit_a_node() {
    let base = || {
        let mut b = MechanismBuilder::new();
        let p = b.node("p", 0.0, 0.0, 0.0);
        let s = b.point_node("s", [1.0, 0.0, 0.0]);
        (b, p, s)
    };
    // a planar beam on a spatial point node
    let (mut b, p, s) = base();
    b.beam(
        "b",
        p,
        s,
        BeamProps::new(1.0, 1.0, 1.0),
        [DefClass::Rigid, DefClass::Rigid, DefClass::Rigid],
    );
    let e = b.build().unwrap_err();
    assert!(matches!(e, ModelError::NodeKind { .. }), "{e}");
    assert!(e.to_string().contains("spatial point"), "{e}");
    // a planar fix mask on a spatial node
    let (mut b, _, s) = base();
    b.fix(s, true, true, true);
    b.fix_coords(s, &[true; 2]);
    let e = b.build().unwrap_err();
    assert!(e.to_string().contains("expected 3: x, y, z"), "{e}");
    // out-of-plane load on a planar node; moment on a point node
    let (mut b, p, _) = base();
    b.load_3d(p, [0.0, 0.0, 1.0], [0.0; 3]);
    assert!(matches!(b.build(), Err(ModelError::NodeMismatch { .. })));
    let (mut b, _, s) = base();
    b.load_3d(s, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
    assert!(matches!(b.build(), Err(ModelError::NodeMismatch { .. })));
    // rotary inertia on a point node
    let (mut b, _, s) = base();
    b.point_mass(s, 1.0, 0.5);
    assert!(matches!(b.build(), Err(ModelError::Unsupported { .. })));
}

#[test]
fn euler_parameter_nodes_get_a_normalisation_unless_their_parameters_are_fixed() {
    // a fixed rigid node needs no normalisation: it builds, with λ normalised
    let mut b = MechanismBuilder::new();
    let r = b.rigid_node("hub", [0.0, 0.0, 2.0], [2.0, 0.0, 0.0, 0.0]);
    b.fix_coords(r, &[true; 7]);
    let m = b.build().unwrap();
    assert_eq!(m.initial_coords(), &[0.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0]);
    assert!(m.elements().is_empty());
    // a free one gets one rigid normalisation on its λ, after the user's
    // elements, carrying the node's point inertia: 7 free coordinates = 6
    // hinge deformations + 1 normalisation
    let mut b = MechanismBuilder::new();
    let g = b.rigid_node("ground", [0.0; 3], [1.0, 0.0, 0.0, 0.0]);
    b.fix_coords(g, &[true; 7]);
    let hub = b.rigid_node("hub", [0.0; 3], [1.0, 0.0, 0.0, 0.0]);
    b.spatial_hinge(
        "pivot",
        g,
        hub,
        [0.0, 0.0, 1.0],
        DefClass::Joint { actuator: None },
    );
    let j = [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]];
    b.point_inertia(hub, j);
    let m = b.build().unwrap();
    let names: Vec<&str> = m.elements().iter().map(|e| e.name.as_str()).collect();
    assert_eq!(names, ["pivot", "hub/norm"]);
    let norm = &m.elements()[1];
    assert_eq!(norm.coords, vec![10, 11, 12, 13]);
    assert!(norm.configuration_mass);
    assert!(m.deformations()[6].kind == flexplant::engine::model::DefKind::Rigid);
    match &norm.kind {
        ElementKind::EulerNorm(e) => assert_eq!(e.inertia.j, j),
        k => panic!("expected the normalisation, got {k:?}"),
    }
    // the first joint's axis is global (here the body frames are global)
    assert_eq!(m.first_joint().unwrap().axis, [0.0, 0.0, 1.0]);
    // a point inertia needs an orientation
    let mut b = MechanismBuilder::new();
    let p = b.point_node("p", [0.0; 3]);
    b.point_inertia(p, j);
    assert!(matches!(b.build(), Err(ModelError::NodeMismatch { .. })));
}

#[test]
fn first_joint_axis_is_the_hinge_axis_in_global_axes_for_rotated_node_frames() {
    // nodes whose body frames are turned 90° about x: the hinge axis given
    // globally along y is stored in the body frame (along z there) and the
    // first joint reports it back in global axes
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let l = [h, h, 0.0, 0.0];
    let mut b = MechanismBuilder::new();
    let g = b.rigid_node("ground", [0.0; 3], l);
    b.fix_coords(g, &[true; 7]);
    let hub = b.rigid_node("hub", [0.0; 3], l);
    b.spatial_hinge(
        "pivot",
        g,
        hub,
        [0.0, 1.0, 0.0],
        DefClass::Joint { actuator: None },
    );
    let a = b.build().unwrap().first_joint().unwrap().axis;
    assert!(
        (a[0]).abs() < 1e-15 && (a[1] - 1.0).abs() < 1e-15 && a[2].abs() < 1e-15,
        "{a:?}"
    );
}
