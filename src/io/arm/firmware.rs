//! The controller's firmware version, and the oldest robocap drives.

use std::fmt;

/// Oldest firmware whose `vc_set_joint_velocity` honours a duration.
pub const MIN_FIRMWARE: FirmwareVersion = FirmwareVersion {
    major: 1,
    minor: 8,
    patch: 0,
};

/// A firmware version `vX.Y.Z`, as the SDK's `_check_version` reads it from `get_version`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
pub struct FirmwareVersion {
    /// X.
    pub major: u16,
    /// Y.
    pub minor: u16,
    /// Z.
    pub patch: u16,
}

impl FirmwareVersion {
    /// The last `vX.Y.Z` (or `VX.Y.Z`) in a version text, e.g. `7,7,XI1303,AC1303,v2.3.0`.
    pub fn parse(text: &str) -> Option<FirmwareVersion> {
        let b = text.as_bytes();
        for start in (0..b.len()).rev() {
            if b[start] != b'v' && b[start] != b'V' {
                continue;
            }
            let mut parts = text[start + 1..].splitn(3, '.');
            let mut num = |last: bool| -> Option<u16> {
                let p = parts.next()?;
                let digits = if last {
                    let end = p.find(|c: char| !c.is_ascii_digit()).unwrap_or(p.len());
                    &p[..end]
                } else {
                    p
                };
                if digits.is_empty() || !digits.bytes().all(|c| c.is_ascii_digit()) {
                    return None;
                }
                digits.parse().ok()
            };
            if let (Some(major), Some(minor), Some(patch)) = (num(false), num(false), num(true)) {
                return Some(FirmwareVersion {
                    major,
                    minor,
                    patch,
                });
            }
        }
        None
    }
}

impl fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}.{}", self.major, self.minor, self.patch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn firmware_versions_parse_like_the_sdk() {
        let v = |s| FirmwareVersion::parse(s);
        assert_eq!(
            v("7,7,XI1303ROBOCAP,AC1303RIG,v2.3.0"),
            Some(FirmwareVersion {
                major: 2,
                minor: 3,
                patch: 0
            })
        );
        assert_eq!(
            v("xArm7 v1.10.12-beta"),
            Some(FirmwareVersion {
                major: 1,
                minor: 10,
                patch: 12
            })
        );
        assert_eq!(v("no version"), None);
        assert_eq!(v("v1.2"), None);
        assert!(v("v1.7.9").unwrap() < MIN_FIRMWARE);
        assert!(v("V1.8.0").unwrap() >= MIN_FIRMWARE);
    }
}
