//! A mesh's size in words, before it is voxelized: its bounding box in the
//! file's units and in metres, a warning when that is no organ's size
//! (the likely `--units` named), and the memory check with what the
//! spacing and units imply.

use hapticell_mesh::Units;

use super::memory;

/// Largest extents a surgical scene's organ plausibly has (m): 5 mm to 1 m.
pub const PLAUSIBLE_EXTENT_M: (f64, f64) = (0.005, 1.0);

const ALL: [Units; 3] = [Units::M, Units::Cm, Units::Mm];

fn largest(e: [f64; 3]) -> f64 {
    e.iter().copied().fold(0.0, f64::max)
}

/// `6.50 x 4.30 x 3.20 cm (0.065 x 0.043 x 0.032 m)`, from the extent in
/// metres under `units`.
pub fn describe(extent_m: [f64; 3], units: Units) -> String {
    let f = extent_m.map(|x| x / units.scale_to_m());
    let m = |v: [f64; 3]| format!("{:.4} x {:.4} x {:.4}", v[0], v[1], v[2]);
    if units == Units::M {
        format!("{} m", m(extent_m))
    } else {
        format!("{} {} ({} m)", m(f), units.name(), m(extent_m))
    }
}

/// The units under which the file's extent is an organ's size, closest to
/// a liver's 15 cm, if `units` does not give one.
pub fn likely_units(extent_m: [f64; 3], units: Units) -> Option<Units> {
    let (lo, hi) = PLAUSIBLE_EXTENT_M;
    let size = largest(extent_m);
    if (lo..=hi).contains(&size) || size <= 0.0 {
        return None;
    }
    let raw = size / units.scale_to_m();
    ALL.into_iter()
        .filter(|u| (lo..=hi).contains(&(raw * u.scale_to_m())))
        .min_by(|a, b| {
            let d = |u: &Units| (raw * u.scale_to_m() / 0.15).ln().abs();
            d(a).total_cmp(&d(b))
        })
}

/// A one-line warning when the extent under `units` is implausible for an
/// organ, naming the likely units.
pub fn units_warning(extent_m: [f64; 3], units: Units) -> Option<String> {
    let (lo, hi) = PLAUSIBLE_EXTENT_M;
    let size = largest(extent_m);
    if (lo..=hi).contains(&size) || size <= 0.0 {
        return None;
    }
    let hint = match likely_units(extent_m, units) {
        Some(u) => format!(
            "; if its coordinates are in {0}, say so (--units {0}, or units = \"{0}\" in [domain]): {1:.4} {0} = {2} m",
            u.name(),
            size / units.scale_to_m(),
            size / units.scale_to_m() * u.scale_to_m()
        ),
        None => String::new(),
    };
    Some(format!(
        "the mesh is {size:.4} m across with units {}, outside an organ's {lo} to {hi} m{hint}",
        units.name()
    ))
}

/// The memory check of voxelizing `extent_m` at `spacing_m`, its error
/// saying what the spacing and units imply and the likely fix.
pub fn check_fits(extent_m: [f64; 3], spacing_m: f64, units: Units) -> Result<(), String> {
    let nodes = memory::lattice_nodes_for_extent(extent_m, spacing_m);
    let limit = hapticell_core::grid::MAX_LATTICE_NODES as u128;
    let fits = if nodes > limit {
        Err(format!(
            "spacing {spacing_m} m needs about {nodes} lattice nodes, more than the engine's limit of {limit}; use a larger spacing"
        ))
    } else {
        memory::check_fits_machine(nodes, spacing_m)
    };
    fits.map_err(|e| {
        let fix = match likely_units(extent_m, units) {
            Some(u) => format!(
                "; the mesh is {:.4} m across with units {}: is the file in {}? (--units {})",
                largest(extent_m),
                units.name(),
                u.name(),
                u.name()
            ),
            None => format!(
                "; the mesh is {} and {spacing_m} m cubes make {:.0} per metre",
                describe(extent_m, units),
                1.0 / spacing_m
            ),
        };
        format!("{e}{fix}")
    })
}

/// Largest relative difference of the model's volume from the input's
/// before `mesh` warns: 5%.
pub const VOLUME_TOLERANCE: f64 = 0.05;

/// A one-line warning when the cube model's volume differs from the
/// input's by more than [`VOLUME_TOLERANCE`]: the thinnest features'
/// size in cubes (estimated as `2 V / A`, the thickness of a plate of the
/// input's volume `V` and area `A`) and the spacing that would meet it
/// (the difference falls about in proportion to the spacing).
pub fn volume_warning(
    model_m3: f64,
    input_m3: f64,
    area_m2: f64,
    spacing_m: f64,
) -> Option<String> {
    if !(input_m3 > 0.0 && area_m2 > 0.0) {
        return None;
    }
    let diff = model_m3 / input_m3 - 1.0;
    if diff.abs() <= VOLUME_TOLERANCE {
        return None;
    }
    let thickness_m = 2.0 * input_m3 / area_m2;
    let suggest = spacing_m * VOLUME_TOLERANCE / diff.abs();
    Some(format!(
        "the model's volume differs from the input's by {:+.1}%: its features are about {:.1} cubes thick (2 V / A = {:.4} m at spacing {spacing_m} m); a spacing of about {:.2e} m would come within {:.0}%",
        100.0 * diff,
        thickness_m / spacing_m,
        thickness_m,
        suggest,
        100.0 * VOLUME_TOLERANCE
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_liver_in_cm_read_as_metres_is_named() {
        // The SOFA liver: 6.5 cm across, read with the default units.
        let e = [6.5, 4.3, 3.2];
        assert_eq!(likely_units(e, Units::M), Some(Units::Cm));
        let w = units_warning(e, Units::M).unwrap();
        assert!(w.contains("--units cm") && w.contains("6.5"), "{w}");
        assert!(units_warning([0.065, 0.043, 0.032], Units::Cm).is_none());
        // Millimetres read as metres: 180 m across; as mm it is 18 cm.
        assert_eq!(
            likely_units([180.0, 120.0, 80.0], Units::M),
            Some(Units::Mm)
        );
        // 2 mm read as metres: too small, a 0.002 m organ; no unit makes it
        // plausible downward, so no hint.
        assert!(
            units_warning([0.002; 3], Units::M)
                .unwrap()
                .contains("outside")
        );
        assert!(volume_warning(1.04, 1.0, 6.0, 0.1).is_none());
        let w = volume_warning(1.386, 1.0, 60.0, 0.002).unwrap();
        assert!(w.contains("+38.6%") && w.contains("16.7 cubes"), "{w}");
        assert_eq!(
            describe([0.065, 0.043, 0.032], Units::Cm),
            "6.5000 x 4.3000 x 3.2000 cm (0.0650 x 0.0430 x 0.0320 m)"
        );
    }
}
