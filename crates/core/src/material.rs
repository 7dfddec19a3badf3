//! Isotropic linear elastic and Kelvin-Voigt viscoelastic materials.
//!
//! Elastic stress: `sigma = lambda tr(eps) I + 2 mu eps`. Kelvin-Voigt adds a
//! viscous stress of the same shape on the strain rate (paper eq. 15):
//! `sigma_v = b tr(eps') I + 2 mu_v eps'`, with the viscous Lame pair derived
//! from one viscosity `eta` and Poisson's ratio `nu` as in the paper:
//!
//! ```text
//! b    = eta nu / ((1 + nu)(1 - 2 nu))
//! mu_v = eta / (2 (1 + nu))
//! ```
//!
//! so that the viscous tensor is the elastic one scaled by the retardation
//! time `tau = eta / E`.
//!
//! ```
//! use hapticell_core::Material;
//! let m = Material::from_young_poisson(1800.0, 0.45, 1000.0, 100.0).unwrap();
//! assert!((m.lambda_pa - 5586.2).abs() < 0.1);
//! assert!((m.mu_pa - 620.7).abs() < 0.1);
//! assert!((m.viscous_lambda_pa_s() - 310.3).abs() < 0.1);
//! assert!((m.viscous_mu_pa_s() - 34.48).abs() < 0.01);
//! ```

use thiserror::Error;

/// Why a set of material parameters was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MaterialError {
    /// A parameter is NaN or infinite.
    #[error("material parameter `{0}` is not a finite number")]
    NotFinite(&'static str),
    /// Poisson's ratio outside the open interval (-1, 0.5).
    #[error("Poisson's ratio {0} is outside (-1, 0.5)")]
    Poisson(f64),
    /// A modulus that must be positive is not.
    #[error("material parameter `{name}` = {value} must be positive")]
    NotPositive {
        /// The parameter's name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A parameter that must not be negative is.
    #[error("material parameter `{name}` = {value} must not be negative")]
    Negative {
        /// The parameter's name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
}

/// An isotropic Kelvin-Voigt material (elastic when `viscosity_pa_s` is 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// First Lame parameter lambda (Pa).
    pub lambda_pa: f64,
    /// Shear modulus mu (Pa).
    pub mu_pa: f64,
    /// Mass density rho (kg/m^3).
    pub density_kg_m3: f64,
    /// Kelvin-Voigt viscosity eta (Pa s); 0 for a purely elastic material.
    pub viscosity_pa_s: f64,
}

impl Material {
    /// The paper's Table 1 liver: E = 1800 Pa, nu = 0.45, rho = 1000 kg/m^3,
    /// eta = 100 Pa s.
    pub fn liver() -> Self {
        Self::from_young_poisson(1800.0, 0.45, 1000.0, 100.0).expect("valid constants")
    }

    /// From the Lame pair, checked: the material must be stable
    /// (mu > 0 and 3 lambda + 2 mu > 0, i.e. nu in (-1, 0.5)).
    pub fn from_lame(
        lambda_pa: f64,
        mu_pa: f64,
        density_kg_m3: f64,
        viscosity_pa_s: f64,
    ) -> Result<Self, MaterialError> {
        let m = Self {
            lambda_pa,
            mu_pa,
            density_kg_m3,
            viscosity_pa_s,
        };
        m.validate()?;
        Ok(m)
    }

    /// From Young's modulus E (Pa) and Poisson's ratio nu, checked.
    pub fn from_young_poisson(
        young_pa: f64,
        poisson: f64,
        density_kg_m3: f64,
        viscosity_pa_s: f64,
    ) -> Result<Self, MaterialError> {
        finite("young", young_pa)?;
        finite("poisson", poisson)?;
        if young_pa <= 0.0 {
            return Err(MaterialError::NotPositive {
                name: "young",
                value: young_pa,
            });
        }
        if !(poisson > -1.0 && poisson < 0.5) {
            return Err(MaterialError::Poisson(poisson));
        }
        let lambda = young_pa * poisson / ((1.0 + poisson) * (1.0 - 2.0 * poisson));
        let mu = young_pa / (2.0 * (1.0 + poisson));
        Self::from_lame(lambda, mu, density_kg_m3, viscosity_pa_s)
    }

    /// Checks every parameter; the constructors call this.
    pub fn validate(&self) -> Result<(), MaterialError> {
        finite("lambda", self.lambda_pa)?;
        finite("mu", self.mu_pa)?;
        finite("density", self.density_kg_m3)?;
        finite("viscosity", self.viscosity_pa_s)?;
        if self.mu_pa <= 0.0 {
            return Err(MaterialError::NotPositive {
                name: "mu",
                value: self.mu_pa,
            });
        }
        if self.density_kg_m3 <= 0.0 {
            return Err(MaterialError::NotPositive {
                name: "density",
                value: self.density_kg_m3,
            });
        }
        if self.viscosity_pa_s < 0.0 {
            return Err(MaterialError::Negative {
                name: "viscosity",
                value: self.viscosity_pa_s,
            });
        }
        let nu = self.poisson();
        if !(nu > -1.0 && nu < 0.5) || 3.0 * self.lambda_pa + 2.0 * self.mu_pa <= 0.0 {
            return Err(MaterialError::Poisson(nu));
        }
        Ok(())
    }

    /// Young's modulus E = mu (3 lambda + 2 mu) / (lambda + mu) (Pa).
    pub fn young(&self) -> f64 {
        self.mu_pa * (3.0 * self.lambda_pa + 2.0 * self.mu_pa) / (self.lambda_pa + self.mu_pa)
    }

    /// Poisson's ratio nu = lambda / (2 (lambda + mu)).
    pub fn poisson(&self) -> f64 {
        self.lambda_pa / (2.0 * (self.lambda_pa + self.mu_pa))
    }

    /// Viscous first Lame parameter b = eta nu / ((1 + nu)(1 - 2 nu)) (Pa s).
    pub fn viscous_lambda_pa_s(&self) -> f64 {
        let nu = self.poisson();
        self.viscosity_pa_s * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    }

    /// Viscous shear parameter mu_v = eta / (2 (1 + nu)) (Pa s).
    pub fn viscous_mu_pa_s(&self) -> f64 {
        self.viscosity_pa_s / (2.0 * (1.0 + self.poisson()))
    }

    /// Retardation time tau = eta / E (s).
    pub fn retardation_time_s(&self) -> f64 {
        self.viscosity_pa_s / self.young()
    }

    /// P-wave modulus lambda + 2 mu (Pa).
    pub fn p_wave_modulus_pa(&self) -> f64 {
        self.lambda_pa + 2.0 * self.mu_pa
    }
}

fn finite(name: &'static str, v: f64) -> Result<(), MaterialError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(MaterialError::NotFinite(name))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table1_values() {
        let m = Material::liver();
        assert!((m.young() - 1800.0).abs() < 1e-9);
        assert!((m.poisson() - 0.45).abs() < 1e-12);
        assert!((m.retardation_time_s() - 0.05556).abs() < 1e-4);
    }

    #[test]
    fn rejects_bad_values() {
        assert_eq!(
            Material::from_young_poisson(1.0, 0.5, 1.0, 0.0),
            Err(MaterialError::Poisson(0.5))
        );
        assert!(Material::from_young_poisson(1.0, -1.0, 1.0, 0.0).is_err());
        assert!(Material::from_young_poisson(-1.0, 0.3, 1.0, 0.0).is_err());
        assert!(Material::from_young_poisson(f64::NAN, 0.3, 1.0, 0.0).is_err());
        assert!(Material::from_young_poisson(1.0, 0.3, 0.0, 0.0).is_err());
        assert!(Material::from_young_poisson(1.0, 0.3, 1.0, -1.0).is_err());
        assert!(Material::from_lame(1.0, 0.0, 1.0, 0.0).is_err());
        assert!(Material::from_lame(-1.0, 1.0, 1.0, 0.0).is_err());
        assert!(Material::from_lame(1.0, 1.0, f64::INFINITY, 0.0).is_err());
    }
}
