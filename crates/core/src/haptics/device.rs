//! Haptic device specifications, after CHAI3D's `cHapticDeviceInfo`.
//!
//! The force pipeline ([`crate::haptics::force`]) respects these limits:
//! the rendered force never exceeds [`DeviceSpec::max_force_n`], the
//! virtual coupling's stiffness and damping default to fractions of
//! [`DeviceSpec::max_stiffness_n_per_m`] and
//! [`DeviceSpec::max_damping_n_s_per_m`].
//!
//! ```
//! use hapticell_core::haptics::DeviceSpec;
//! let falcon = DeviceSpec::preset("falcon").unwrap();
//! assert_eq!(falcon.max_force_n, 8.0);
//! assert!(DeviceSpec::preset("joystick").is_none());
//! ```

use thiserror::Error;

/// Why a device specification was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DeviceError {
    /// A limit is zero, negative, NaN or infinite.
    #[error("device `{device}`: `{field}` = {value} must be a positive finite number")]
    Limit {
        /// The device's name.
        device: &'static str,
        /// Which limit.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

/// What a haptic device can render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceSpec {
    /// The device's name (a preset name for the presets).
    pub name: &'static str,
    /// Largest force the device renders continuously (N).
    pub max_force_n: f64,
    /// Largest stiffness it renders stably (N/m).
    pub max_stiffness_n_per_m: f64,
    /// Largest damping it renders stably (N s/m).
    pub max_damping_n_s_per_m: f64,
    /// Radius of its physical workspace (m).
    pub workspace_radius_m: f64,
}

impl DeviceSpec {
    /// Novint Falcon, the paper's device: 8 N, 3000 N/m, 20 N s/m, 0.04 m
    /// (the values CHAI3D's Falcon driver reports).
    pub fn falcon() -> Self {
        Self {
            name: "falcon",
            max_force_n: 8.0,
            max_stiffness_n_per_m: 3000.0,
            max_damping_n_s_per_m: 20.0,
            workspace_radius_m: 0.04,
        }
    }

    /// Geomagic (3D Systems) Touch, formerly Phantom Omni: 3.3 N, 400 N/m,
    /// 0.075 m. The damping limit, 3.5 N s/m, is this project's choice (a
    /// conservative value for a light, low-friction device; CHAI3D's value
    /// for the Touch could not be checked here).
    pub fn touch() -> Self {
        Self {
            name: "touch",
            max_force_n: 3.3,
            max_stiffness_n_per_m: 400.0,
            max_damping_n_s_per_m: 3.5,
            workspace_radius_m: 0.075,
        }
    }

    /// A preset by name: `"falcon"`, `"touch"` (also `"geomagic-touch"`,
    /// `"phantom-omni"`, `"novint-falcon"`), case-insensitive.
    pub fn preset(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "falcon" | "novint-falcon" | "novint falcon" => Some(Self::falcon()),
            "touch" | "geomagic-touch" | "geomagic touch" | "phantom-omni" | "omni" => {
                Some(Self::touch())
            }
            _ => None,
        }
    }

    /// The names [`DeviceSpec::preset`] accepts first (for messages).
    pub const PRESET_NAMES: [&'static str; 2] = ["falcon", "touch"];

    /// Checks every limit is a positive finite number.
    pub fn validate(&self) -> Result<(), DeviceError> {
        for (field, value) in [
            ("max_force_n", self.max_force_n),
            ("max_stiffness_n_per_m", self.max_stiffness_n_per_m),
            ("max_damping_n_s_per_m", self.max_damping_n_s_per_m),
            ("workspace_radius_m", self.workspace_radius_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(DeviceError::Limit {
                    device: self.name,
                    field,
                    value,
                });
            }
        }
        Ok(())
    }
}

impl Default for DeviceSpec {
    /// The paper's device, the Falcon.
    fn default() -> Self {
        Self::falcon()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets() {
        let f = DeviceSpec::falcon();
        assert_eq!(
            (
                f.max_force_n,
                f.max_stiffness_n_per_m,
                f.max_damping_n_s_per_m,
                f.workspace_radius_m
            ),
            (8.0, 3000.0, 20.0, 0.04)
        );
        let t = DeviceSpec::preset("Touch").unwrap();
        assert_eq!(
            (t.max_force_n, t.max_stiffness_n_per_m, t.workspace_radius_m),
            (3.3, 400.0, 0.075)
        );
        for n in DeviceSpec::PRESET_NAMES {
            assert!(DeviceSpec::preset(n).unwrap().validate().is_ok());
        }
        let bad = DeviceSpec {
            max_force_n: f64::NAN,
            ..f
        };
        assert!(bad.validate().is_err());
    }
}
