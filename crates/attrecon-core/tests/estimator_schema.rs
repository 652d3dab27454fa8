//! The tuning knobs' schema: every knob resolves to its default, lands in the configuration it
//! names, and a value outside its range is refused with the knob's name.

use attrecon_core::estimator::schema::{self, KnobDefault, KNOBS};
use attrecon_core::estimator::{EstimatorConfig, EstimatorError};
use attrecon_core::nalgebra::Matrix3;
use attrecon_core::Quaternion;

fn config() -> EstimatorConfig {
    EstimatorConfig::with_mountings(
        Matrix3::from_diagonal(&attrecon_core::nalgebra::Vector3::new(9.0, 10.0, 14.0)),
        Quaternion::IDENTITY,
        Quaternion::IDENTITY,
        Quaternion::IDENTITY,
    )
}

#[test]
fn knob_names_are_unique_and_defaults_inside_their_ranges() {
    for (i, knob) in KNOBS.iter().enumerate() {
        assert!(
            KNOBS[..i].iter().all(|k| k.name != knob.name),
            "{} twice",
            knob.name
        );
        assert!(knob.low <= knob.high, "{}", knob.name);
        match knob.default {
            KnobDefault::Value(v) => assert!(v >= knob.low && v <= knob.high, "{}", knob.name),
            KnobDefault::SameAs(other) => {
                let position = KNOBS.iter().position(|k| k.name == other).unwrap();
                assert!(position < i, "{} defaults to a later knob", knob.name);
            }
        }
    }
}

/// A value inside the knob's range and away from its default (for a count, the end of its
/// range that is not its default).
fn probe(index: usize) -> f64 {
    let knob = &KNOBS[index];
    if knob.whole {
        return if knob.default == KnobDefault::Value(knob.high) {
            knob.low
        } else {
            knob.high
        };
    }
    let high = knob.high.min(knob.low + 1.0);
    knob.low + (high - knob.low) * (0.3 + 0.02 * index as f64)
}

#[test]
fn each_knob_reaches_a_field_of_its_own() {
    // All knobs set to distinct values; putting any one back to its default must change the
    // configuration (two knobs writing one field would leave the earlier one without effect).
    let given = |skip: Option<usize>| {
        move |name: &str| {
            let i = KNOBS.iter().position(|k| k.name == name).unwrap();
            (Some(i) != skip).then(|| probe(i))
        }
    };
    let mut all = config();
    schema::apply(&mut all, given(None)).unwrap();
    for (i, knob) in KNOBS.iter().enumerate() {
        let mut c = config();
        schema::apply(&mut c, given(Some(i))).unwrap();
        assert_ne!(c, all, "{} has no field of its own", knob.name);
    }
    // The renamed fields land where the filter reads them.
    let v = |name: &str| probe(KNOBS.iter().position(|k| k.name == name).unwrap());
    assert_eq!(all.field_error_sigma_nT, v("field_model_error_nT"));
    assert_eq!(
        all.field_error_correlation_s,
        v("field_model_error_correlation_s")
    );
    assert_eq!(
        all.field_error_noise_interval_s,
        v("field_model_error_noise_interval_s")
    );
    assert_eq!(all.co2_height_sigma_km, v("co2_height_error_km"));
    assert_eq!(
        all.process_noise.omega_rad_s_per_sqrt_s,
        v("rate_random_walk_rad_s_per_sqrt_s")
    );
}

#[test]
fn the_spin_axis_walk_follows_the_transverse_one_unless_given() {
    let walk = 3e-9;
    let mut c = config();
    schema::apply(&mut c, |name| {
        (name == "disturbance_torque_random_walk_N_m_per_sqrt_s").then_some(walk)
    })
    .unwrap();
    assert_eq!(
        c.process_noise.disturbance_torque_spin_axis_N_m_per_sqrt_s,
        walk
    );
}

#[test]
fn a_value_outside_its_range_is_refused_by_name() {
    let mut c = config();
    let err =
        schema::apply(&mut c, |name| (name == "gate_probability").then_some(0.2)).unwrap_err();
    match err {
        EstimatorError::Config { name, message } => {
            assert_eq!(name, "gate_probability");
            assert!(message.contains("gate_probability is 0.2"), "{message}");
        }
        other => panic!("{other}"),
    }
}
