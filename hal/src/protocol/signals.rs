//! The scaled integers on the wire, as validated newtypes.
//!
//! Each signal is an integer count of a fixed step, little-endian on the wire. A value holds
//! only raw counts inside the signal's range, so emitting can never fail; converting from SI
//! rounds to the nearest step and refuses NaN, infinity and values outside the range.
//!
//! | signal       | raw   | step        | range                 | why this step and range                          |
//! | ------------ | ----- | ----------- | --------------------- | ------------------------------------------------ |
//! | [`Torque`]   | i16   | 1 mN·m      | ±32.767 N·m           | limits are 3–9 N·m; 1 mN·m ≪ a drive's current resolution |
//! | [`Angle`]    | i16   | 0.1 mrad    | ±π (±31416)           | a joint angle is reported in (−π, π]; 0.1 mrad beats a 14-bit encoder (0.38 mrad) |
//! | [`Velocity`] | i14   | 0.01 rad/s  | −81.92 … 81.91 rad/s  | 4× the fastest speed the servo limits assume (20 rad/s) |
//! | [`HipX`]     | i32   | 10 µm       | ±21.47 km             | the boom's unwound arc length never wraps        |
//! | [`HipZ`]     | i16   | 0.1 mm      | ±3.2767 m             | covers the gate's −0.5 … 2 m plausibility range  |

use super::Error;

macro_rules! scaled_signal {
    (
        $(#[$meta:meta])*
        $name:ident($raw:ty) {
            signal: $signal:literal,
            unit: $unit:literal,
            per_unit: $per_unit:expr,
            raw_range: $min:expr, $max:expr,
            from_si: $from_si:ident,
            to_si: $to_si:ident $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
        pub struct $name($raw);

        impl $name {
            /// The signal's name in `footfall.dbc`.
            pub const SIGNAL: &'static str = $signal;
            #[doc = concat!("Raw counts per ", $unit, ".")]
            pub const PER_UNIT: f32 = $per_unit;
            /// The smallest raw value allowed.
            pub const MIN_RAW: $raw = $min;
            /// The largest raw value allowed.
            pub const MAX_RAW: $raw = $max;
            /// The smallest value.
            pub const MIN: $name = $name($min);
            /// The largest value.
            pub const MAX: $name = $name($max);

            /// The value with raw count `raw`, if it is inside the range.
            // For signals that use their type's full range the check is always true.
            #[allow(unused_comparisons)]
            pub const fn from_raw(raw: $raw) -> Result<$name, Error> {
                if raw < $min || raw > $max {
                    Err(Error::OutOfRange {
                        signal: $signal,
                        raw: raw as i64,
                    })
                } else {
                    Ok($name(raw))
                }
            }

            /// The raw count.
            pub const fn raw(self) -> $raw {
                self.0
            }

            #[doc = concat!("The nearest value to `value` (", $unit, "); NaN, infinity and values \
                             outside the range are errors.")]
            pub fn $from_si(value: f32) -> Result<$name, Error> {
                // PER_UNIT is a whole number of counts per unit.
                const PER_UNIT_INT: u32 = $per_unit as u32;
                let counts = round_counts(value, PER_UNIT_INT, $signal)?;
                if counts < Self::MIN_RAW as i64 || counts > Self::MAX_RAW as i64 {
                    return Err(Error::OutOfRange {
                        signal: $signal,
                        raw: counts,
                    });
                }
                Ok($name(counts as $raw))
            }

            #[doc = concat!("The value, ", $unit, ".")]
            pub fn $to_si(self) -> f32 {
                self.0 as f32 / Self::PER_UNIT
            }
        }
    };
}

/// `value · per_unit` rounded to the nearest integer (half away from zero), in i64 so that any
/// finite f32 that could be in range is represented; far-out values saturate, and the caller's
/// range check refuses them.
///
/// In integers only (the Cortex-M4F has no double-precision FPU): a finite f32 is m·2^e with
/// m < 2^24, and `per_unit` < 2^32, so m·per_unit is exact in a u64 and the rounding a shift.
/// The result is the exactly rounded product, which is also what the f64 formula
/// `(value as f64 · per_unit as f64 ± 0.5) as i64` gives for every f32 ([`round_counts_f64`],
/// the reference the tests hold this to: the f64 product of two f32 is exact, and adding 0.5
/// to it is exact whenever the result can differ from 0).
fn round_counts(value: f32, per_unit: u32, signal: &'static str) -> Result<i64, Error> {
    if !value.is_finite() {
        return Err(Error::NonFinite { signal });
    }
    let bits = value.to_bits();
    let negative = bits >> 31 != 0;
    let biased = ((bits >> 23) & 0xff) as i32;
    let fraction = bits & 0x7f_ffff;
    // value = m · 2^e; subnormals have no implicit bit.
    let (m, e) = if biased == 0 {
        (fraction, -149)
    } else {
        (fraction | 0x80_0000, biased - 150)
    };
    let product = u64::from(m) * u64::from(per_unit);
    if e < 0 {
        // |value| < 2^23, every value a signal can hold: the product shifted right, rounded
        // half away from zero on the magnitude. (P + 2^(s−1)) >> s is ((P >> (s−1)) + 1) >> 1,
        // which needs no 64-bit addition; P < 2^56, so a shift of 57 or more leaves 0.
        let shift = e.unsigned_abs();
        let magnitude = if shift > 57 {
            0
        } else {
            (((product >> (shift - 1)) + 1) >> 1) as i64
        };
        return Ok(if negative { -magnitude } else { magnitude });
    }
    // Saturate where the shift would overflow the u64.
    let e = e.unsigned_abs();
    let magnitude = if e < product.leading_zeros() {
        product << e
    } else {
        u64::MAX
    };
    // `as` in the f64 formula saturates at i64::MIN and i64::MAX.
    Ok(if negative {
        if magnitude > i64::MAX as u64 {
            i64::MIN
        } else {
            -(magnitude as i64)
        }
    } else {
        magnitude.min(i64::MAX as u64) as i64
    })
}

/// The f64 formula [`round_counts`] replaces: the reference of its tests.
#[cfg(test)]
fn round_counts_f64(value: f32, per_unit: f32) -> i64 {
    let scaled = f64::from(value) * f64::from(per_unit);
    let rounded = if scaled >= 0.0 {
        scaled + 0.5
    } else {
        scaled - 0.5
    };
    rounded as i64
}

scaled_signal! {
    /// A joint torque command, 1 mN·m per count. The raw value −32768 is not a torque: in a
    /// `COMMAND` frame it means "torque off" ([`super::JointCommand::Off`]).
    Torque(i16) {
        signal: "Torque",
        unit: "N·m",
        per_unit: 1_000.0,
        raw_range: -32_767, 32_767,
        from_si: from_nm,
        to_si: nm,
    }
}

scaled_signal! {
    /// A joint angle (Table III convention), 0.1 mrad per count, within ±π.
    Angle(i16) {
        signal: "Angle",
        unit: "rad",
        per_unit: 10_000.0,
        // ±π rounded out to the next count, so ±π itself is representable.
        raw_range: -31_416, 31_416,
        from_si: from_rad,
        to_si: rad,
    }
}

scaled_signal! {
    /// A joint angular velocity, 0.01 rad/s per count, 14 bits on the wire.
    Velocity(i16) {
        signal: "Velocity",
        unit: "rad/s",
        per_unit: 100.0,
        raw_range: -8_192, 8_191,
        from_si: from_rad_s,
        to_si: rad_s,
    }
}

scaled_signal! {
    /// The hip's horizontal position from the boom, 10 µm per count.
    HipX(i32) {
        signal: "HipX",
        unit: "m",
        per_unit: 100_000.0,
        raw_range: i32::MIN, i32::MAX,
        from_si: from_m,
        to_si: m,
    }
}

scaled_signal! {
    /// The hip's height above the ground below it, from the boom, 0.1 mm per count.
    HipZ(i16) {
        signal: "HipZ",
        unit: "m",
        per_unit: 10_000.0,
        raw_range: i16::MIN, i16::MAX,
        from_si: from_m,
        to_si: m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn conversion_rounds_to_the_nearest_step() {
        assert_eq!(Torque::from_nm(1.2346).unwrap().raw(), 1_235);
        assert_eq!(Torque::from_nm(1.2344).unwrap().raw(), 1_234);
        assert_eq!(Torque::from_nm(-0.0006).unwrap().raw(), -1);
        assert_eq!(Torque::from_nm(0.0004).unwrap().raw(), 0);
        assert_eq!(
            Angle::from_rad(core::f32::consts::PI).unwrap().raw(),
            31_416
        );
        assert_eq!(Velocity::from_rad_s(-81.92).unwrap(), Velocity::MIN);
        assert_eq!(HipX::from_m(12.345_67).unwrap().raw(), 1_234_567);
    }

    #[test]
    fn values_outside_the_range_or_not_finite_are_refused() {
        assert_eq!(
            Angle::from_rad(3.2),
            Err(Error::OutOfRange {
                signal: "Angle",
                raw: 32_000
            })
        );
        assert_eq!(
            Velocity::from_rad_s(81.92),
            Err(Error::OutOfRange {
                signal: "Velocity",
                raw: 8_192
            })
        );
        assert_eq!(
            Torque::from_nm(f32::NAN),
            Err(Error::NonFinite { signal: "Torque" })
        );
        assert!(Torque::from_nm(f32::INFINITY).is_err());
        assert!(Torque::from_nm(-32.768).is_err(), "−32768 is the off code");
        assert!(HipX::from_m(1e9).is_err());
        assert!(Angle::from_raw(31_417).is_err());
        assert!(Angle::from_raw(-31_416).is_ok());
    }

    // The integer rounding against the f64 formula it replaced, for each signal's scale: every
    // f32 whose bit pattern is a multiple of 61 (all exponents, both signs, 70 million values),
    // and around every rounding edge of every count in the signal's range (the ten f32 on
    // either side of (k ± ½)/per_unit), and the specials.
    fn agrees_with_f64(per_unit: f32, counts: core::ops::RangeInclusive<i64>, stride: u32) {
        let n = per_unit as u32;
        assert_eq!(
            (n as f32).to_bits(),
            per_unit.to_bits(),
            "a whole number of counts"
        );
        let check = |v: f32| {
            if v.is_finite() {
                assert_eq!(
                    round_counts(v, n, "test").unwrap(),
                    round_counts_f64(v, per_unit),
                    "{v:e} ({:#010x}) at {per_unit}",
                    v.to_bits()
                );
            } else {
                assert!(round_counts(v, n, "test").is_err());
            }
        };
        let mut bits = 0u32;
        while let Some(next) = bits.checked_add(stride) {
            check(f32::from_bits(bits));
            bits = next;
        }
        for k in counts.step_by(1) {
            for edge in [k as f64 - 0.5, k as f64 + 0.5] {
                let centre = (edge / f64::from(per_unit)) as f32;
                let mut v = centre;
                let mut w = centre;
                for _ in 0..10 {
                    check(v);
                    check(w);
                    v = v.next_up();
                    w = w.next_down();
                }
            }
        }
        for v in [
            0.0,
            -0.0,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            f32::MAX,
            f32::MIN,
        ] {
            check(v);
        }
        check(f32::from_bits(1));
        check(f32::NAN);
        check(f32::INFINITY);
    }

    #[test]
    fn the_integer_rounding_gives_the_f64_formulas_counts_for_the_small_signals() {
        agrees_with_f64(Torque::PER_UNIT, -32_768..=32_768, 61);
        agrees_with_f64(Angle::PER_UNIT, -31_417..=31_417, 61);
        agrees_with_f64(Velocity::PER_UNIT, -8_193..=8_192, 61);
    }

    #[test]
    fn the_integer_rounding_gives_the_f64_formulas_counts_for_the_hip() {
        agrees_with_f64(HipZ::PER_UNIT, -32_769..=32_768, 61);
        // HipX's range is ±2^31 counts: its edges near zero, near the boom's few metres, and at
        // the ends of the range.
        agrees_with_f64(HipX::PER_UNIT, -70_000..=70_000, 61);
        agrees_with_f64(HipX::PER_UNIT, 1_000_000..=1_070_000, 61);
        agrees_with_f64(
            HipX::PER_UNIT,
            i64::from(i32::MAX) - 10_000..=i64::from(i32::MAX) + 10,
            61,
        );
    }

    proptest! {
        #[test]
        fn si_round_trip_is_within_half_a_step(v in -core::f32::consts::PI..core::f32::consts::PI) {
            let back = Angle::from_rad(v).unwrap().rad();
            prop_assert!((back - v).abs() <= 0.5 / Angle::PER_UNIT + 1e-6);
        }

        #[test]
        fn raw_round_trip_is_exact(raw in -8_192i16..=8_191) {
            let v = Velocity::from_raw(raw).unwrap();
            prop_assert_eq!(Velocity::from_rad_s(v.rad_s()).unwrap(), v);
        }
    }
}
