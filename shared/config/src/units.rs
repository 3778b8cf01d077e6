//! Validated values and unit conversions, checked by serde while the file is
//! parsed, so the error carries the parser's key path and line.
//!
//! Each type deserializes from a TOML number (integers are accepted where a
//! float is expected) and refuses non-finite values. The unit types store SI
//! and say in their name which unit the file uses: `Deg` is written in degrees
//! and read with [`Deg::rad`].

use std::fmt;
use std::marker::PhantomData;
use std::time::Duration;

use serde::Deserialize;
use serde::de::{self, Deserializer, Visitor};

/// Deserializes a TOML number (an integer or a float) and checks it with
/// `check`, inside the value's own deserializer: the parser then locates an
/// error at the value itself, also when it is one element of an array
/// (`k_force[3]`, not `k_force`). The basis of every type of this module;
/// for crates' own checked numbers.
pub fn checked_number<'de, D, T>(
    deserializer: D,
    check: impl FnOnce(f64) -> Result<T, String>,
) -> Result<T, D::Error>
where
    D: Deserializer<'de>,
{
    struct Number<F, T>(F, PhantomData<T>);

    impl<'de, F: FnOnce(f64) -> Result<T, String>, T> Visitor<'de> for Number<F, T> {
        type Value = T;

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a number")
        }

        fn visit_f64<E: de::Error>(self, v: f64) -> Result<T, E> {
            (self.0)(v).map_err(E::custom)
        }

        fn visit_i64<E: de::Error>(self, v: i64) -> Result<T, E> {
            // Integers are accepted where a number is expected.
            self.visit_f64(v as f64)
        }

        fn visit_u64<E: de::Error>(self, v: u64) -> Result<T, E> {
            self.visit_f64(v as f64)
        }
    }

    deserializer.deserialize_f64(Number(check, PhantomData))
}

macro_rules! checked_number {
    ($(#[$doc:meta])* $name:ident, $expected:literal, |$v:ident| $valid:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
        pub struct $name(f64);

        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                checked_number(d, Self::new)
            }
        }

        impl $name {
            /// The value, if it is valid for this type.
            pub fn new($v: f64) -> Result<Self, String> {
                if $v.is_finite() && $valid {
                    Ok(Self($v))
                } else {
                    Err(format!(concat!("expected ", $expected, ", got {}"), $v))
                }
            }

            /// The value.
            pub fn get(self) -> f64 {
                self.0
            }
        }

        impl TryFrom<f64> for $name {
            type Error = String;
            fn try_from(v: f64) -> Result<Self, String> {
                Self::new(v)
            }
        }

        impl From<$name> for f64 {
            fn from(v: $name) -> f64 {
                v.0
            }
        }
    };
}

checked_number!(
    /// Any finite number (NaN and infinities are refused).
    Finite, "a finite number", |v| true
);
checked_number!(
    /// A finite number > 0.
    Positive, "a positive number", |v| v > 0.0
);
checked_number!(
    /// A finite number ≥ 0.
    NonNegative, "a non-negative number", |v| v >= 0.0
);
/// The longest span and the highest rate a config may give (about 31
/// years; a period of 1 ns): far beyond any real setting, and within what a
/// [`Duration`] holds, so converting never overflows.
pub const MAX_SECONDS: f64 = 1e9;

checked_number!(
    /// A time span in seconds, > 0 and at most [`MAX_SECONDS`] (keys ending in `_s`).
    Seconds, "a positive number of seconds, at most 1e9", |v| v > 0.0 && v <= MAX_SECONDS
);
checked_number!(
    /// A rate in hertz, from 1e-9 to 1e9 (keys ending in `_hz`): its period is
    /// a [`Seconds`].
    Hz, "a positive rate in Hz, from 1e-9 to 1e9", |v| (1.0 / MAX_SECONDS..=MAX_SECONDS).contains(&v)
);

impl Seconds {
    /// The span as a [`Duration`].
    pub fn duration(self) -> Duration {
        Duration::from_secs_f64(self.0)
    }
}

impl Hz {
    /// One period of this rate.
    pub fn period(self) -> Duration {
        Duration::from_secs_f64(1.0 / self.0)
    }
}

/// An angle written in degrees, read in radians.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct Deg(f64);

impl<'de> Deserialize<'de> for Deg {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        checked_number(d, Self::new)
    }
}

impl Deg {
    /// From a value in degrees.
    pub fn new(deg: f64) -> Result<Self, String> {
        if deg.is_finite() {
            Ok(Self(deg.to_radians()))
        } else {
            Err(format!("expected a finite number of degrees, got {deg}"))
        }
    }

    /// The angle in radians.
    pub fn rad(self) -> f64 {
        self.0
    }

    /// The angle in degrees, as written.
    pub fn deg(self) -> f64 {
        self.0.to_degrees()
    }
}

/// Angles written in degrees, read in radians, element by element.
pub fn rad<const N: usize>(deg: [Deg; N]) -> [f64; N] {
    deg.map(Deg::rad)
}

/// Plain numbers of validated values.
pub fn values<T: Into<f64> + Copy, const N: usize>(v: [T; N]) -> [f64; N] {
    v.map(Into::into)
}

/// A name used in channel and file names: 1–32 characters of `a-z`, `0-9`
/// and `-`, not starting with `-` (system prefixes, instances, services).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Deserialize)]
#[serde(try_from = "String")]
pub struct Name(String);

impl Name {
    /// The name, if it has the allowed form.
    pub fn new(value: impl Into<String>) -> Result<Self, String> {
        let value = value.into();
        let ok = !value.is_empty()
            && value.len() <= 32
            && value
                .bytes()
                .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
            && !value.starts_with('-');
        if ok {
            Ok(Self(value))
        } else {
            Err(format!(
                "expected 1-32 characters of a-z, 0-9 and '-', not starting with '-', got \"{value}\""
            ))
        }
    }

    /// The name as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for Name {
    type Error = String;
    fn try_from(v: String) -> Result<Self, String> {
        Self::new(v)
    }
}

impl From<Name> for String {
    fn from(n: Name) -> String {
        n.0
    }
}

impl std::fmt::Display for Name {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
