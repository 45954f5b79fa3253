//! JSON encoding of f64 values that may be non-finite.
//!
//! JSON has no NaN or infinity, and the last frame of a run that stopped on a
//! non-finite value must still be recorded. Finite values are JSON numbers;
//! NaN, +inf and -inf are the strings `"NaN"`, `"Infinity"` and `"-Infinity"`.

use serde::de::{self, Deserializer, Visitor};
use serde::ser::Serializer;
use serde::{Deserialize, Serialize};

/// One f64 as a JSON number, or a string when it is not finite.
#[derive(Clone, Copy, Debug)]
pub(crate) struct JF64(pub f64);

impl Serialize for JF64 {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let v = self.0;
        if v.is_finite() {
            s.serialize_f64(v)
        } else if v.is_nan() {
            s.serialize_str("NaN")
        } else if v > 0.0 {
            s.serialize_str("Infinity")
        } else {
            s.serialize_str("-Infinity")
        }
    }
}

impl<'de> Deserialize<'de> for JF64 {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = JF64;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number or one of \"NaN\", \"Infinity\", \"-Infinity\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<JF64, E> {
                Ok(JF64(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<JF64, E> {
                Ok(JF64(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<JF64, E> {
                Ok(JF64(v as f64))
            }
            fn visit_unit<E: de::Error>(self) -> Result<JF64, E> {
                Ok(JF64(f64::NAN))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<JF64, E> {
                match v {
                    "NaN" => Ok(JF64(f64::NAN)),
                    "Infinity" => Ok(JF64(f64::INFINITY)),
                    "-Infinity" => Ok(JF64(f64::NEG_INFINITY)),
                    _ => Err(E::invalid_value(de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// `#[serde(with = "crate::json::f64")]`
pub(crate) mod f64 {
    use super::*;
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        JF64(*v).serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(JF64::deserialize(d)?.0)
    }
}

/// `#[serde(with = "crate::json::vec")]`
pub(crate) mod vec {
    use super::*;
    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|x| JF64(*x)))
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<JF64>::deserialize(d)?
            .into_iter()
            .map(|x| x.0)
            .collect())
    }
}

/// `#[serde(with = "crate::json::vec3")]`
pub(crate) mod vec3 {
    use super::*;
    pub fn serialize<S: Serializer>(v: &[[f64; 3]], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|p| [JF64(p[0]), JF64(p[1]), JF64(p[2])]))
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 3]>, D::Error> {
        Ok(Vec::<[JF64; 3]>::deserialize(d)?
            .into_iter()
            .map(|p| [p[0].0, p[1].0, p[2].0])
            .collect())
    }
}
