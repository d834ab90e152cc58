//! Unit tests: every table rule has a failing case; XML order and GUID.

use crate::*;

fn var(name: &str, c: Causality, v: Variability, start: Option<f64>) -> Variable {
    Variable {
        name: name.to_string(),
        description: format!("the {name}"),
        causality: c,
        variability: v,
        initial: None,
        kind: Kind::Real,
        unit: Some("rad".to_string()),
        start,
        min: None,
        max: None,
        display_unit: None,
        depends_on: None,
        initial_depends_on: None,
    }
}

fn good() -> ModelDescription {
    use Causality::*;
    use Variability::*;
    let mut mode = var("mode", Parameter, Fixed, Some(2.0));
    mode.kind = Kind::Enumeration("Mode".into());
    mode.unit = None;
    let mut n = var("n", Parameter, Fixed, Some(3.0));
    n.kind = Kind::Integer;
    n.unit = None;
    ModelDescription {
        model_name: "test".into(),
        description: "a test table & <escapes>".into(),
        variables: vec![
            var("u[1]", Input, Continuous, Some(0.0)),
            var("arm.theta", Output, Continuous, None),
            var("k", Parameter, Tunable, Some(1.5)),
            mode,
            n,
            var("k2", CalculatedParameter, Fixed, None),
            var("tip.dx[1,2]", Local, Continuous, None),
        ],
        enumerations: vec![Enumeration {
            name: "Mode".into(),
            items: vec![("a".into(), "first".into()), ("b".into(), "second".into())],
        }],
        log_categories: vec![("logAll".into(), "everything".into())],
        default_experiment: DefaultExperiment {
            start_time: 0.0,
            stop_time: 1.0,
            step_size: Some(1e-3),
        },
        info: Info::default(),
    }
}

fn problems(md: &ModelDescription) -> Vec<String> {
    md.validate().err().map(|e| e.problems).unwrap_or_default()
}

fn fails_with(md: &ModelDescription, needle: &str) {
    let p = problems(md);
    assert!(
        p.iter().any(|m| m.contains(needle)),
        "expected a problem containing {needle:?}, got {p:?}"
    );
}

#[test]
fn good_table_validates() {
    assert_eq!(problems(&good()), Vec::<String>::new());
}

#[test]
fn duplicate_names_are_rejected() {
    let mut md = good();
    md.variables[2].name = "u[1]".into();
    fails_with(&md, "expected unique");
}

#[test]
fn structured_name_syntax_is_enforced() {
    for ok in ["a", "a.b[1]", "T[1,1,2]", "_x.y_2[10].z"] {
        assert!(is_structured_name(ok), "{ok}");
    }
    for bad in [
        "", "1a", "dq(1)", "dq[ 1]", "a..b", "a.", "a[]", "a[1", "a b", "a[1,]", "a/b",
    ] {
        assert!(!is_structured_name(bad), "{bad}");
    }
    let mut md = good();
    md.variables[1].name = "dq(1)".into();
    fails_with(&md, "structured name");
}

#[test]
fn illegal_causality_variability_is_rejected() {
    let mut md = good();
    md.variables[2].variability = Variability::Continuous; // parameter continuous
    fails_with(&md, "does not allow variability");
    let mut md = good();
    md.variables[0].variability = Variability::Fixed; // input fixed
    fails_with(&md, "does not allow variability");
}

#[test]
fn non_real_continuous_is_rejected() {
    let mut md = good();
    md.variables[4].causality = Causality::Local;
    md.variables[4].variability = Variability::Continuous;
    md.variables[4].start = None;
    fails_with(&md, "non-Real");
}

#[test]
fn initial_on_input_is_rejected() {
    let mut md = good();
    md.variables[0].initial = Some(Initial::Exact);
    fails_with(&md, "initial Exact is not allowed");
}

#[test]
fn parameter_with_calculated_initial_is_rejected() {
    let mut md = good();
    md.variables[2].initial = Some(Initial::Calculated);
    md.variables[2].start = None;
    fails_with(&md, "initial Calculated is not allowed");
}

#[test]
fn input_and_parameter_need_start() {
    let mut md = good();
    md.variables[0].start = None;
    fails_with(&md, "expected a start value");
    let mut md = good();
    md.variables[2].start = None;
    fails_with(&md, "expected a start value");
}

#[test]
fn calculated_with_start_is_rejected() {
    let mut md = good();
    md.variables[1].start = Some(0.0);
    fails_with(&md, "expected no start value");
    let mut md = good();
    md.variables[1].initial = Some(Initial::Approx);
    md.variables[1].start = Some(0.0);
    assert_eq!(problems(&md), Vec::<String>::new());
}

#[test]
fn non_finite_and_ill_typed_starts_are_rejected() {
    let mut md = good();
    md.variables[2].start = Some(f64::NAN);
    fails_with(&md, "finite start");
    let mut md = good();
    md.variables[4].start = Some(2.5);
    fails_with(&md, "Integer start");
}

#[test]
fn unknown_unit_is_rejected() {
    let mut md = good();
    md.variables[1].unit = Some("ms".into());
    fails_with(&md, "unit `ms` is not in the unit catalogue");
    assert!(md.to_xml("{x}").is_err());
    let mut md = good();
    md.variables[4].unit = Some("m".into());
    fails_with(&md, "only Real variables may have a unit");
}

#[test]
fn undeclared_enumeration_and_out_of_range_start_are_rejected() {
    let mut md = good();
    md.variables[3].kind = Kind::Enumeration("Nope".into());
    fails_with(&md, "`Nope` is not declared");
    let mut md = good();
    md.variables[3].start = Some(3.0);
    fails_with(&md, "expected an item of `Mode`");
    let mut md = good();
    md.enumerations[0].items.clear();
    fails_with(&md, "at least one item");
}

#[test]
fn bad_default_experiment_is_rejected() {
    let mut md = good();
    md.default_experiment.stop_time = -1.0;
    fails_with(&md, "startTime < stopTime");
    let mut md = good();
    md.default_experiment.step_size = Some(0.0);
    fails_with(&md, "stepSize > 0");
}

#[test]
fn duplicate_log_category_is_rejected() {
    let mut md = good();
    md.log_categories.push(("logAll".into(), "again".into()));
    fails_with(&md, "log category `logAll`");
}

#[test]
fn xml_elements_follow_schema_order() {
    let xml = good().to_xml("{g}").unwrap();
    let order = [
        "<CoSimulation",
        "<UnitDefinitions",
        "<TypeDefinitions",
        "<LogCategories",
        "<DefaultExperiment",
        "<ModelVariables",
        "<ModelStructure",
        "<Outputs",
        "<InitialUnknowns",
    ];
    let pos: Vec<usize> = order
        .iter()
        .map(|t| {
            xml.find(t)
                .unwrap_or_else(|| panic!("{t} missing in\n{xml}"))
        })
        .collect();
    assert!(pos.windows(2).all(|w| w[0] < w[1]), "{pos:?}\n{xml}");
    assert!(xml.contains(r#"fmiVersion="2.0""#));
    assert!(xml.contains(r#"variableNamingConvention="structured""#));
    assert!(xml.contains(r#"canBeInstantiatedOnlyOncePerProcess="false""#));
    assert!(xml.contains("a test table &amp; &lt;escapes&gt;"));
}

#[test]
fn unit_definitions_list_exactly_the_units_used() {
    let mut md = good();
    md.variables[2].unit = Some("N.m".into());
    let xml = md.to_xml("{g}").unwrap();
    assert_eq!(xml.matches("<Unit ").count(), 2, "{xml}");
    assert!(xml.contains(r#"<Unit name="N.m">"#));
    assert!(xml.contains(r#"<BaseUnit kg="1" m="2" s="-2"/>"#), "{xml}");
    assert!(xml.contains(r#"<DisplayUnit name="deg""#));
    assert!(!xml.contains(r#"<Unit name="m">"#));
}

#[test]
fn initial_unknowns_are_calculated_outputs_and_calculated_parameters() {
    let mut md = good();
    // an exact output is not an initial unknown
    md.variables.push(var(
        "y_exact",
        Causality::Output,
        Variability::Continuous,
        Some(1.0),
    ));
    md.variables.last_mut().unwrap().initial = Some(Initial::Exact);
    assert_eq!(md.initial_unknowns(), vec![1, 5]);
    let xml = md.to_xml("{g}").unwrap();
    let iu = &xml[xml.find("<InitialUnknowns>").unwrap()..];
    assert!(
        iu.contains(r#"index="2""#) && iu.contains(r#"index="6""#) && !iu.contains(r#"index="8""#)
    );
    let outs = &xml[xml.find("<Outputs>").unwrap()..xml.find("</Outputs>").unwrap()];
    assert_eq!(outs.matches("<Unknown").count(), 2);
}

#[test]
fn guid_is_deterministic_and_content_dependent() {
    let a = good().guid().unwrap();
    assert_eq!(a, good().guid().unwrap());
    assert_eq!(a.len(), 38);
    let b: Vec<usize> = a[1..37].split('-').map(str::len).collect();
    assert_eq!(b, vec![8, 4, 4, 4, 12]);
    let mut md = good();
    md.variables[2].start = Some(1.5000000001);
    assert_ne!(a, md.guid().unwrap());
    let (g, xml) = good().to_xml_with_guid().unwrap();
    assert!(xml.contains(&format!(r#"guid="{g}""#)));
}

#[test]
fn fnv1a_128_matches_reference_vectors() {
    // FNV-1a 128 of "" is the offset basis; of "a" from the FNV reference tables.
    assert_eq!(fnv1a_128(b""), 0x6c62272e07bb014262b821756295c58d);
    assert_eq!(fnv1a_128(b"a"), 0xd228cb696f1a8caf78912b704e4a8964);
}

#[test]
fn the_guid_changes_with_the_resources_and_not_without() {
    let md = good();
    let a = md.guid_with_resources(b"scene EI = 3025").unwrap();
    let b = md.guid_with_resources(b"scene EI = 30").unwrap();
    assert_ne!(a, b);
    assert_eq!(a, md.guid_with_resources(b"scene EI = 3025").unwrap());
    assert_eq!(md.guid_with_resources(&[]).unwrap(), md.guid().unwrap());
    let (g, xml) = md.to_xml_with_resources(b"scene EI = 30").unwrap();
    assert_eq!(g, b);
    assert!(xml.contains(&format!(r#"guid="{b}""#)));
}

#[test]
fn output_dependencies_are_written_as_one_based_indices() {
    let mut md = good();
    // arm.theta (vr 1): no direct feedthrough; initially on u[1] (vr 0) and k (vr 2)
    md.variables[1] = md.variables[1]
        .clone()
        .with_dependencies(vec![], vec![0, 2]);
    let xml = md.to_xml("{g}").unwrap();
    let structure = &xml[xml.find("<ModelStructure>").unwrap()..];
    assert!(
        structure.contains(
            r#"<Outputs>
      <Unknown index="2" dependencies=""/>"#
        ),
        "{structure}"
    );
    assert!(
        structure.contains(
            r#"<InitialUnknowns>
      <Unknown index="2" dependencies="1 3"/>"#
        ),
        "{structure}"
    );
    // None: the attribute is omitted (depends on every known)
    let plain = good().to_xml("{g}").unwrap();
    assert!(!plain.contains("dependencies"));
}

#[test]
fn dependencies_on_non_knowns_or_unsorted_are_rejected() {
    let mut md = good();
    // vr 6 is a local: not a known of the Outputs
    md.variables[1] = md.variables[1].clone().with_dependencies(vec![6], vec![]);
    fails_with(&md, "dependency on value reference 6: expected an input");
    let mut md = good();
    md.variables[1] = md.variables[1]
        .clone()
        .with_dependencies(vec![], vec![2, 0]);
    fails_with(&md, "sorted and unique");
    let mut md = good();
    // a calculated parameter is not a known of the InitialUnknowns
    md.variables[1] = md.variables[1].clone().with_dependencies(vec![], vec![5]);
    fails_with(&md, "dependency on value reference 5");
    let mut md = good();
    md.variables[2] = md.variables[2].clone().with_dependencies(vec![0], vec![0]);
    fails_with(&md, "only outputs declare dependencies");
}

#[test]
fn bounds_are_written_and_a_start_outside_them_is_rejected() {
    let mut md = good();
    md.variables[4] = md.variables[4].clone().with_range(Some(1.0), Some(8.0));
    md.variables[2] = md.variables[2].clone().with_range(Some(0.0), None);
    let xml = md.to_xml("{g}").unwrap();
    assert!(
        xml.contains(r#"<Integer min="1" max="8" start="3"/>"#),
        "{xml}"
    );
    assert!(xml.contains(r#"min="0.0" start="1.5"/>"#), "{xml}");
    md.variables[4].max = Some(2.0);
    fails_with(&md, "start = 3 is outside min..max = 1 .. 2");
    md.variables[4].max = Some(f64::NAN);
    fails_with(&md, "expected finite min <= max");
}

#[test]
fn a_display_unit_must_belong_to_the_unit() {
    let mut md = good();
    md.variables[2].unit = Some("rad/s".into());
    md.variables[2] = md.variables[2].clone().with_display_unit("Hz");
    let xml = md.to_xml("{g}").unwrap();
    assert!(xml.contains(r#"unit="rad/s" displayUnit="Hz""#), "{xml}");
    // 1 Hz = 2 pi rad/s: the factor maps 2 pi rad/s to 1 Hz
    let f = unit_definition("rad/s").unwrap().display[1];
    assert_eq!(f.0, "Hz");
    assert!((f.1 * 2.0 * std::f64::consts::PI - 1.0).abs() < 1e-15);
    md.variables[2] = md.variables[2].clone().with_display_unit("mm");
    fails_with(&md, "display unit `mm` is not a display unit");
}

#[test]
fn header_fields_are_written_and_the_date_does_not_change_the_guid() {
    let mut md = good();
    md.info = Info {
        version: Some("0.1.0".into()),
        author: Some("flexplant".into()),
        license: Some("MIT OR Apache-2.0".into()),
        copyright: None,
        generation_date_and_time: Some("2026-12-15T00:00:00Z".into()),
    };
    let (guid, xml) = md.to_xml_with_guid().unwrap();
    for a in [
        r#"author="flexplant""#,
        r#"version="0.1.0""#,
        r#"license="MIT OR Apache-2.0""#,
        r#"generationDateAndTime="2026-12-15T00:00:00Z""#,
    ] {
        assert!(xml.contains(a), "{a} in {xml}");
    }
    let mut later = md.clone();
    later.info.generation_date_and_time = Some("2027-01-01T00:00:00Z".into());
    assert_eq!(later.guid().unwrap(), guid);
    let mut other = md.clone();
    other.info.version = Some("0.2.0".into());
    assert_ne!(other.guid().unwrap(), guid);
}

#[test]
fn gain_unit_has_the_si_exponents_of_torque_per_angle() {
    let d = unit_definition("N.m/rad").unwrap();
    assert_eq!((d.kg, d.m, d.s, d.rad), (1, 2, -2, -1));
}
