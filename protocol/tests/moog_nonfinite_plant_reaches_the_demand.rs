//! Found while writing the `moog_datagram` fuzz target (not a panic, so not fixed here; ignored
//! until the dialect is fixed — run with `--ignored`): the power-up homing starts from
//! `PlantState.measured` as given, so a plant snapshot with NaN or out-of-stroke positions before
//! the first call makes every homing demand NaN or out of the actuator limits (the same values
//! reach the FAULT 3 drives-off demand). The fuzz target therefore feeds only physical plant
//! snapshots; a plant that reports garbage should get a counter and the neutral fallback, like
//! a missing one.

use vmp_protocol::moog::fuzzing::{
    fixture_dialect, fixture_info, fixture_plant, settings_from_flags,
};
use vmp_protocol::{Dialect, Instant};

#[test]
#[ignore = "open: MoogDialect homes from non-finite / out-of-stroke measured positions"]
fn homing_demands_stay_finite_and_in_limits_whatever_the_plant_reports() {
    for bad in [f64::NAN, f64::INFINITY, 5.0, -5.0] {
        let mut d = fixture_dialect(settings_from_flags(0));
        let mut p = fixture_plant();
        p.measured = vec![bad; 6];
        d.handle_plant(Instant::ZERO, &p);
        d.handle_timeout(Instant::from_millis(10));
        let info = fixture_info();
        if let Some(x) = d.poll_demand() {
            for (t, a) in x.targets.iter().zip(&info.actuators) {
                assert!(
                    t.is_finite() && *t >= a.min && *t <= a.max,
                    "measured {bad}: demand {:?}",
                    x.targets
                );
            }
        }
    }
}
