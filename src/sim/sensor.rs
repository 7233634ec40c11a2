//! The virtual IMU's low-pass filter.
//!
//! The plate's specific force, differentiated from the simulated velocity at the sensing point,
//! carries the servo chatter a real plate has too (each encoder count through Kd is a torque
//! step; on the T3R3 it shows at about 120 Hz, 0.16–0.28 m/s² standard deviation at rest). A
//! real accelerometer or rate gyro does not report that raw: it has a bandwidth. The filter here
//! is a Butterworth low-pass of order 1, 2 or 4 (order 0: none), discretised at the controller
//! rate by the bilinear transform with the cut-off pre-warped, run once per tick on each axis.
//!
//! Its delay is stated, not guessed: [`LowPass::delay`] is the group delay at 0 Hz, the lag of
//! a slowly varying signal (a ramp comes out exactly that late once the filter has settled). For
//! an analogue Butterworth of cut-off ω = 2π·f_c it is 1/ω (order 1), √2/ω (order 2) and
//! 2.613/ω (order 4); the discrete filter's figure is computed from its own coefficients.

use std::f64::consts::{PI, SQRT_2};

use crate::config::FilterError;
use crate::config::{check_filter, SensorSection};

/// One second-order (or first-order, with b2 = a2 = 0) section, transposed direct form II.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Section {
    b: [f64; 3],
    /// a1, a2 (a0 = 1).
    a: [f64; 2],
    s: [f64; 2],
}

impl Section {
    fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.s[0];
        self.s[0] = self.b[1] * x - self.a[0] * y + self.s[1];
        self.s[1] = self.b[2] * x - self.a[1] * y;
        y
    }

    /// The state of a section that has seen the constant `x` for ever (its DC gain is 1).
    fn settle(&mut self, x: f64) {
        self.s[1] = (self.b[2] - self.a[1]) * x;
        self.s[0] = (self.b[1] - self.a[0]) * x + self.s[1];
    }

    /// Group delay at 0 Hz, samples.
    fn delay(&self) -> f64 {
        let nb = self.b[1] + 2.0 * self.b[2];
        let sb = self.b[0] + self.b[1] + self.b[2];
        let na = self.a[0] + 2.0 * self.a[1];
        let sa = 1.0 + self.a[0] + self.a[1];
        nb / sb - na / sa
    }
}

/// A Butterworth low-pass filter on one signal, stepped once per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct LowPass {
    sections: Vec<Section>,
    dt: f64,
    started: bool,
}

impl LowPass {
    /// A Butterworth low-pass of `order` (0 = pass-through, 1, 2 or 4) with its −3 dB point at
    /// `cutoff` Hz, for samples `dt` s apart.
    pub fn butterworth(order: u32, cutoff: f64, dt: f64) -> Result<LowPass, FilterError> {
        check_filter(order, cutoff, dt)?;
        // Pre-warped analogue cut-off, in units of 2/dt (so s = (1 − z⁻¹)/(1 + z⁻¹) below).
        let k = (PI * cutoff * dt).tan();
        let second = |q: f64| {
            // H(s) = 1 / (s²/w² + s/(Q·w) + 1) with s → (1 − z⁻¹)/(1 + z⁻¹), w = k.
            let n = 1.0 / (1.0 + k / q + k * k);
            let b0 = k * k * n;
            Section {
                b: [b0, 2.0 * b0, b0],
                a: [2.0 * (k * k - 1.0) * n, (1.0 - k / q + k * k) * n],
                s: [0.0; 2],
            }
        };
        let sections = match order {
            0 => Vec::new(),
            1 => {
                let n = 1.0 / (1.0 + k);
                vec![Section {
                    b: [k * n, k * n, 0.0],
                    a: [(k - 1.0) * n, 0.0],
                    s: [0.0; 2],
                }]
            }
            2 => vec![second(1.0 / SQRT_2)],
            4 => vec![
                second(1.0 / (2.0 * (PI / 8.0).cos())),
                second(1.0 / (2.0 * (3.0 * PI / 8.0).cos())),
            ],
            other => return Err(FilterError::Order(other)),
        };
        Ok(LowPass {
            sections,
            dt,
            started: false,
        })
    }

    /// Filter one sample. The first sample settles the filter on it (no start-up transient:
    /// a sensor at rest reads −g from the first tick).
    pub fn step(&mut self, x: f64) -> f64 {
        if !self.started {
            self.started = true;
            for s in &mut self.sections {
                s.settle(x);
            }
        }
        self.sections.iter_mut().fold(x, |x, s| s.step(x))
    }

    /// The delay the filter adds to a slowly varying signal (group delay at 0 Hz), s.
    pub fn delay(&self) -> f64 {
        self.sections.iter().map(Section::delay).sum::<f64>() * self.dt
    }

    /// Gain at `f` Hz (1 at 0 Hz).
    pub fn gain(&self, f: f64) -> f64 {
        let w = 2.0 * PI * f * self.dt;
        let z1 = num_complex(w.cos(), -w.sin());
        let z2 = num_complex((2.0 * w).cos(), -(2.0 * w).sin());
        self.sections
            .iter()
            .map(|s| {
                let num = add(
                    add(num_complex(s.b[0], 0.0), scale(z1, s.b[1])),
                    scale(z2, s.b[2]),
                );
                let den = add(
                    add(num_complex(1.0, 0.0), scale(z1, s.a[0])),
                    scale(z2, s.a[1]),
                );
                norm(num) / norm(den)
            })
            .product()
    }
}

fn num_complex(re: f64, im: f64) -> (f64, f64) {
    (re, im)
}
fn add(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    (a.0 + b.0, a.1 + b.1)
}
fn scale(a: (f64, f64), k: f64) -> (f64, f64) {
    (a.0 * k, a.1 * k)
}
fn norm(a: (f64, f64)) -> f64 {
    a.0.hypot(a.1)
}

/// The IMU's filters: specific force (3 axes) and angular velocity (3 axes).
#[derive(Debug, Clone, PartialEq)]
pub struct ImuFilter {
    accel: [LowPass; 3],
    gyro: [LowPass; 3],
}

impl ImuFilter {
    pub fn new(
        order: u32,
        accel_cutoff: f64,
        gyro_cutoff: f64,
        dt: f64,
    ) -> Result<ImuFilter, FilterError> {
        let a = LowPass::butterworth(order, accel_cutoff, dt)?;
        let g = LowPass::butterworth(order, gyro_cutoff, dt)?;
        Ok(ImuFilter {
            accel: [a.clone(), a.clone(), a],
            gyro: [g.clone(), g.clone(), g],
        })
    }

    /// The filters of a validated `[sensor]` section at the controller period `dt` (a
    /// section that was not validated at that period gets none).
    pub fn of(sensor: &SensorSection, dt: f64) -> ImuFilter {
        ImuFilter::new(
            sensor.filter_order,
            sensor.accel_bandwidth_hz,
            sensor.gyro_bandwidth_hz,
            dt,
        )
        .unwrap_or_else(|_| ImuFilter::pass_through())
    }

    /// No filtering: the sensor reports the simulated values as they are.
    pub fn pass_through() -> ImuFilter {
        let p = LowPass {
            sections: Vec::new(),
            dt: 1.0,
            started: false,
        };
        ImuFilter {
            accel: [p.clone(), p.clone(), p.clone()],
            gyro: [p.clone(), p.clone(), p],
        }
    }

    /// Filter one reading: (specific force, angular velocity) → the sensor's output.
    pub fn step(&mut self, force: [f64; 3], rate: [f64; 3]) -> ([f64; 3], [f64; 3]) {
        let mut f = [0.0; 3];
        let mut w = [0.0; 3];
        for i in 0..3 {
            f[i] = self.accel[i].step(force[i]);
            w[i] = self.gyro[i].step(rate[i]);
        }
        (f, w)
    }

    /// Delays of the accelerometer's and the gyro's filters, s.
    pub fn delays(&self) -> (f64, f64) {
        (self.accel[0].delay(), self.gyro[0].delay())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    #[test]
    fn dc_gain_is_one_and_a_constant_passes_from_the_first_sample() {
        for order in [1, 2, 4] {
            let mut f = LowPass::butterworth(order, 30.0, DT).unwrap();
            assert!((f.gain(0.0) - 1.0).abs() < 1e-12, "order {order}");
            for _ in 0..100 {
                let y = f.step(-9.81);
                assert!((y + 9.81).abs() < 1e-12, "order {order}: {y}");
            }
            // A step settles at the new value.
            let mut y = 0.0;
            for _ in 0..2000 {
                y = f.step(1.0);
            }
            assert!((y - 1.0).abs() < 1e-9, "order {order}: {y}");
        }
    }

    #[test]
    fn the_cutoff_is_minus_3_db_and_the_chatter_is_attenuated() {
        for (order, at_120) in [(1, 0.30), (2, 0.07), (4, 0.0055)] {
            let f = LowPass::butterworth(order, 30.0, DT).unwrap();
            assert!(
                (f.gain(30.0) - SQRT_2.recip()).abs() < 1e-9,
                "order {order}"
            );
            let g = f.gain(120.0);
            assert!(g < at_120, "order {order}: gain at 120 Hz {g}");
        }
        // And measured on a signal: a 120 Hz sine of amplitude 1 comes out below 0.07.
        let mut f = LowPass::butterworth(2, 30.0, DT).unwrap();
        let mut peak: f64 = 0.0;
        for k in 0..2000 {
            let y = f.step((2.0 * PI * 120.0 * k as f64 * DT).sin());
            if k > 500 {
                peak = peak.max(y.abs());
            }
        }
        assert!(peak < 0.07, "{peak}");
    }

    #[test]
    fn a_ramp_comes_out_late_by_the_stated_delay() {
        for order in [1, 2, 4] {
            let mut f = LowPass::butterworth(order, 30.0, DT).unwrap();
            let d = f.delay();
            let analogue = match order {
                1 => 1.0,
                2 => SQRT_2,
                _ => 2.0 * ((PI / 8.0).cos() + (3.0 * PI / 8.0).cos()),
            } / (2.0 * PI * 30.0);
            assert!(
                (d - analogue).abs() < 0.02 * analogue,
                "order {order}: {d} vs {analogue}"
            );
            let mut y = 0.0;
            let n = 3000;
            for k in 0..=n {
                y = f.step(k as f64 * DT);
            }
            let lag = n as f64 * DT - y;
            assert!(
                (lag - d).abs() < 1e-9,
                "order {order}: ramp lags {lag} s, stated {d} s"
            );
        }
    }

    #[test]
    fn order_zero_passes_through_and_bad_settings_are_errors() {
        let mut f = LowPass::butterworth(0, 0.0, DT).unwrap();
        assert_eq!(f.step(3.5), 3.5);
        assert_eq!(f.delay(), 0.0);
        assert_eq!(
            LowPass::butterworth(3, 30.0, DT),
            Err(FilterError::Order(3))
        );
        for bad in [0.0, -1.0, 500.0, f64::NAN, f64::INFINITY] {
            assert!(LowPass::butterworth(2, bad, DT).is_err(), "{bad}");
        }
    }
}
