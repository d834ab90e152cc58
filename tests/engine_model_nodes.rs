//! Nodes know their coordinates: node kinds with their own coordinate counts
//! and per-node coordinate addresses, and the builder's checks of what does
//! not fit a node (a planar swing on shifted addresses is in
//! `engine_core_physics`).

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
    // a free one asks for the element by node name (until it is plugged in,
    // refused rather than left without |λ| = 1)
    let mut b = MechanismBuilder::new();
    let r = b.rigid_node("hub", [0.0; 3], [1.0, 0.0, 0.0, 0.0]);
    b.fix_coords(r, &[true, true, true, false, false, false, false]);
    match b.build() {
        Err(ModelError::Unsupported { what }) => assert!(what.contains("`hub`"), "{what}"),
        other => panic!("expected Unsupported, got {other:?}"),
    }
}
