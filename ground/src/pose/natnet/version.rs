//! The NatNet bitstream version, and the one parser every binary uses for it (the ground's
//! `pose.natnet_version`, sim-link's `--natnet-version`), so a spelling accepted by one is accepted by
//! the other with the same meaning.
//!
//! Which Motive streams what (NaturalPoint's release notes and SDK samples):
//!
//! | Motive | NatNet bitstream | frame layout |
//! | --- | --- | --- |
//! | 2.0 – 2.3 | 3.0 / 3.1 | no section byte counts, no assets, no precision timestamp |
//! | 3.0 | **4.0** | the same as 3.x (4.0 changed only the model definitions: marker names) |
//! | 3.1 and later | 4.1 (3.1+), 4.2 (3.2+) | a byte count after every section count, assets, precision timestamp |
//!
//! So "Motive 3" does not say which layout: Motive 3.0 streams 4.0, which reads like 3.x.

use core::fmt;
use core::str::FromStr;

/// A NatNet bitstream version (major.minor; the build and revision digits never change the layout).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NatNetVersion {
    /// Major version.
    pub major: u8,
    /// Minor version.
    pub minor: u8,
}

impl NatNetVersion {
    /// NatNet 3.0 (Motive 2.x).
    pub const V3: Self = Self::new(3, 0);
    /// NatNet 4.0 (Motive 3.0): the 3.x frame layout.
    pub const V40: Self = Self::new(4, 0);
    /// NatNet 4.1 (Motive 3.1+): section byte counts, assets, precision timestamp.
    pub const V41: Self = Self::new(4, 1);

    /// The oldest bitstream parsed here: 3.0 moved rigid-body markers out of the frame and added
    /// the three high-resolution stamps the latency comes from.
    pub const OLDEST: Self = Self::V3;

    /// A version from its two numbers.
    pub const fn new(major: u8, minor: u8) -> Self {
        Self { major, minor }
    }

    /// The version bytes of a `NAT_SERVERINFO` (major, minor, build, revision).
    pub fn from_bytes(b: [u8; 4]) -> Self {
        Self::new(b[0], b[1])
    }

    /// Whether every section count is followed by its size in bytes (4.1+).
    pub fn has_section_sizes(self) -> bool {
        self >= Self::V41
    }

    /// Whether the frame has an asset section after the skeletons (4.1+).
    pub fn has_assets(self) -> bool {
        self >= Self::V41
    }

    /// Whether the frame suffix has the precision (PTP) timestamp (4.1+).
    pub fn has_precision_timestamp(self) -> bool {
        self >= Self::V41
    }

    /// Whether rigid-body descriptions carry marker names (4.0+).
    pub fn has_marker_names(self) -> bool {
        self >= Self::V40
    }

    /// Whether rigid-body descriptions carry an orientation quaternion (4.2+).
    pub fn has_description_quaternion(self) -> bool {
        self >= Self::new(4, 2)
    }

    /// Parses every documented spelling: `3`, `3.0`, `3.1`, `4`, `4.0`, `4.1`, `4.2`, with up to four
    /// components (`4.1.0.0`, as Motive prints it), an optional `v`/`V` or `NatNet ` prefix. A bare
    /// major means minor 0 (`4` is 4.0, the 3.x layout). Versions before 3.0 are refused.
    pub fn parse(s: &str) -> Result<Self, String> {
        let t = s.trim();
        let t = t
            .strip_prefix("NatNet")
            .or_else(|| t.strip_prefix("natnet"))
            .unwrap_or(t)
            .trim_start();
        let t = t
            .strip_prefix('v')
            .or_else(|| t.strip_prefix('V'))
            .unwrap_or(t);
        let parts: Vec<&str> = t.split('.').collect();
        let bad = || {
            format!(
                "NatNet version {s:?} is not a version like 3.0, 4.0, 4.1 or 4.1.0.0 (Motive 2.x \
                 streams 3.x, Motive 3.0 streams 4.0, Motive 3.1 and later 4.1+)"
            )
        };
        if parts.is_empty() || parts.len() > 4 {
            return Err(bad());
        }
        let mut n = [0u8; 2];
        for (i, p) in parts.iter().enumerate() {
            if p.is_empty() || !p.bytes().all(|c| c.is_ascii_digit()) {
                return Err(bad());
            }
            let v: u8 = p.parse().map_err(|_| bad())?;
            if i < 2 {
                n[i] = v;
            }
        }
        let v = Self::new(n[0], n[1]);
        if v < Self::OLDEST {
            return Err(format!(
                "NatNet {v} is not supported (the rigid-body layout before 3.0 differs): set Motive's \
                 streaming bitstream to 3.0 or later"
            ));
        }
        Ok(v)
    }
}

impl fmt::Display for NatNetVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

impl FromStr for NatNetVersion {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::parse(s)
    }
}

impl serde::Serialize for NatNetVersion {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for NatNetVersion {
    /// A string (`"4.1"`), or a TOML number (`4.1`, `3`) for people who leave the quotes off.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = NatNetVersion;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a NatNet version such as \"3.0\", \"4.0\" or \"4.1\"")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<NatNetVersion, E> {
                NatNetVersion::parse(v).map_err(E::custom)
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<NatNetVersion, E> {
                self.visit_str(&v.to_string())
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<NatNetVersion, E> {
                self.visit_str(&v.to_string())
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<NatNetVersion, E> {
                self.visit_str(&v.to_string())
            }
        }
        d.deserialize_any(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_documented_spelling_parses_the_same() {
        for (s, v) in [
            ("3", NatNetVersion::V3),
            ("3.0", NatNetVersion::V3),
            ("3.1", NatNetVersion::new(3, 1)),
            ("4", NatNetVersion::V40),
            ("4.0", NatNetVersion::V40),
            ("4.0.0.0", NatNetVersion::V40),
            ("4.1", NatNetVersion::V41),
            (" v4.1 ", NatNetVersion::V41),
            ("NatNet 4.1.0.0", NatNetVersion::V41),
            ("4.2", NatNetVersion::new(4, 2)),
        ] {
            assert_eq!(NatNetVersion::parse(s), Ok(v), "{s:?}");
        }
        for bad in ["", "4.", "x", "4.1.0.0.0", "2.10", "4.-1", "300", "4,1"] {
            assert!(NatNetVersion::parse(bad).is_err(), "{bad:?} parsed");
        }
    }

    #[test]
    fn motive_3_0_streams_the_3_x_layout() {
        assert!(!NatNetVersion::V40.has_section_sizes());
        assert!(!NatNetVersion::V40.has_precision_timestamp());
        assert!(NatNetVersion::V40.has_marker_names());
        assert!(NatNetVersion::V41.has_section_sizes() && NatNetVersion::V41.has_assets());
        assert!(NatNetVersion::new(5, 0).has_section_sizes());
    }

    #[test]
    fn toml_strings_and_numbers() {
        #[derive(serde::Deserialize)]
        struct T {
            v: NatNetVersion,
        }
        for (src, want) in [
            ("v = \"4.1\"", NatNetVersion::V41),
            ("v = 4.1", NatNetVersion::V41),
            ("v = 3", NatNetVersion::V3),
            ("v = \"4\"", NatNetVersion::V40),
        ] {
            assert_eq!(toml::from_str::<T>(src).expect(src).v, want, "{src}");
        }
        assert!(toml::from_str::<T>("v = \"2.9\"").is_err());
        assert_eq!(NatNetVersion::V41.to_string(), "4.1");
    }
}
