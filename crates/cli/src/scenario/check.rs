//! The value checks of a scenario, one per section of the file, in the
//! order [`super::Scenario`]'s checker runs them. Each takes its section's
//! raw values (and what it depends on from the sections before it) and
//! returns the checked values or a one-line error naming the key.

use std::path::Path;

use hapticell_core::{Components, Material, Method, Region, TemplateKind};

use super::raw::{
    self, RawDisplacement, RawDomain, RawFixed, RawHaptics, RawLoad, RawModel, RawOutput, RawProbe,
    RawRegionMaterial, RawSolve, RawSweep, SolveKind,
};
use super::{
    Displacement, Domain, Fixed, KeyPath, Load, LoadKind, MaterialShape, Placed, Probe,
    RegionMaterial, ScenarioError, Solve, Source, box_region, check_units, components, finite3,
    memory, region, resolve_file,
};

/// `[domain]`: the geometry and its spacing (m): a box of whole cubes, a
/// mesh file, or a built-in model.
pub(super) fn domain(
    src: &Source,
    base: &Path,
    d: &RawDomain,
) -> Result<(Domain, f64), ScenarioError> {
    let dk = KeyPath::root("domain");
    let h = d.spacing;
    if !(h.is_finite() && h > 0.0) {
        return Err(src.error(
            &dk.key("spacing"),
            format!("spacing must be a positive length in metres, got {h}"),
        ));
    }
    if d.scale.is_some() && d.mesh.is_none() {
        return Err(src.error(&dk.key("scale"), "`scale` applies to a `mesh`"));
    }
    if let Some(b) = &d.builtin {
        if d.bbox.is_some() || d.mesh.is_some() {
            return Err(src.error(&dk, "give one of `box`, `mesh` or `builtin`, not several"));
        }
        if d.units.is_some() {
            return Err(src.error(&dk.key("units"), "`units` applies to a `mesh`"));
        }
        if b != "liver-phantom" {
            return Err(src.error(
                &dk.key("builtin"),
                format!("unknown built-in model `{b}`; the one there is: `liver-phantom`"),
            ));
        }
    }
    let domain = match (&d.bbox, &d.mesh) {
        (None, None) if d.builtin.is_some() => Domain::Phantom,
        (Some(_), Some(_)) => {
            return Err(src.error(&dk, "give either `box` or `mesh`, not both"));
        }
        (None, None) => return Err(src.error(&dk, "needs a `box` or a `mesh`")),
        (Some(b), None) => {
            if d.units.is_some() {
                return Err(src.error(
                    &dk.key("units"),
                    "`units` applies to a `mesh`; a box is in metres",
                ));
            }
            let bk = dk.key("box");
            let region = box_region(src, &bk, b)?;
            let Region::Box { min, max } = region else {
                unreachable!()
            };
            let mut cubes = [0usize; 3];
            for a in 0..3 {
                let extent = max[a] - min[a];
                let n = (extent / h).round();
                if n < 1.0 || (n * h - extent).abs() > 1e-6 * extent.max(h) {
                    return Err(src.error(
                        &bk,
                        format!(
                            "the box's extent {extent} m along {} is not a whole number (>= 1) of cubes of spacing {h} m",
                            ["x", "y", "z"][a]
                        ),
                    ));
                }
                if n > 1e7 {
                    return Err(src.error(
                        &bk,
                        format!("{n} cubes along an axis is far too many; use a larger spacing"),
                    ));
                }
                cubes[a] = n as usize;
            }
            hapticell_core::grid::check_size(cubes).map_err(|e| src.error(&bk, e.to_string()))?;
            memory::check_fits_machine(memory::lattice_nodes(cubes), h)
                .map_err(|e| src.error(&bk, e))?;
            Domain::Box { min, cubes }
        }
        (None, Some(m)) => {
            let units = d.units.clone().unwrap_or_else(|| "m".into());
            check_units(src, &dk.key("units"), &units)?;
            let scale = d.scale.unwrap_or(1.0);
            if !(scale.is_finite() && scale > 0.0) {
                return Err(src.error(
                    &dk.key("scale"),
                    format!("scale must be a positive number, got {scale}"),
                ));
            }
            let path = resolve_file(src, base, &dk.key("mesh"), m, "mesh file")?;
            Domain::Mesh { path, units, scale }
        }
    };
    Ok((domain, h))
}

/// `[model]`: the templates, and the displacement scale (m) if given.
pub(super) fn model(src: &Source, m: &RawModel) -> Result<TemplateKind, ScenarioError> {
    let templates = match m.templates {
        None | Some(raw::Templates::Hex) => TemplateKind::Hex,
        Some(raw::Templates::Fd) => TemplateKind::Fd,
    };
    if let Some(s) = m.displacement_scale
        && !(s.is_finite() && s > 0.0)
    {
        return Err(src.error(
            &KeyPath::root("model").key("displacement_scale"),
            format!("must be a positive length in metres, got {s}"),
        ));
    }
    Ok(templates)
}

/// The checked `[solve]` section.
pub(super) struct SolveSection {
    pub solve: Solve,
    pub tolerance: f64,
    pub max_iterations: usize,
    pub method: Method,
    pub physics_method: Method,
}

/// `[solve]`: static or dynamic (with its times, s), the tolerance, the
/// iteration budget, and the method (which depends on the templates).
pub(super) fn solve(
    src: &Source,
    rs: &RawSolve,
    templates: TemplateKind,
) -> Result<SolveSection, ScenarioError> {
    let sk = KeyPath::root("solve");
    let kind = rs.kind.unwrap_or_default();
    let solve = match kind {
        SolveKind::Static => {
            for (name, v) in [
                ("dt", rs.dt),
                ("duration", rs.duration),
                ("output_every", rs.output_every),
            ] {
                if v.is_some() {
                    return Err(src.error(
                        &sk.key(name),
                        format!("`{name}` applies only to kind = \"dynamic\""),
                    ));
                }
            }
            Solve::Static
        }
        SolveKind::Dynamic => {
            let get = |name: &str, v: Option<f64>| -> Result<f64, ScenarioError> {
                match v {
                    None => {
                        Err(src.error(&sk, format!("kind = \"dynamic\" needs `{name}` (seconds)")))
                    }
                    Some(x) if !(x.is_finite() && x > 0.0) => Err(src.error(
                        &sk.key(name),
                        format!("must be a positive time in seconds, got {x}"),
                    )),
                    Some(x) => Ok(x),
                }
            };
            let dt_s = get("dt", rs.dt)?;
            let duration_s = get("duration", rs.duration)?;
            let output_every_s = match rs.output_every {
                None => dt_s,
                Some(_) => get("output_every", rs.output_every)?,
            };
            if duration_s / dt_s > 1e8 {
                return Err(src.error(
                    &sk.key("duration"),
                    format!("{duration_s} s at dt = {dt_s} s is more than 1e8 steps"),
                ));
            }
            if output_every_s < dt_s * (1.0 - 1e-9) {
                return Err(src.error(
                    &sk.key("output_every"),
                    format!("must be at least dt = {dt_s} s, got {output_every_s}"),
                ));
            }
            Solve::Dynamic {
                dt_s,
                duration_s,
                output_every_s,
            }
        }
    };
    let tolerance = rs.tolerance.unwrap_or(1e-8);
    if !(tolerance.is_finite() && tolerance > 0.0 && tolerance < 1.0) {
        return Err(src.error(
            &sk.key("tolerance"),
            format!("must be a relative residual in (0, 1), got {tolerance}"),
        ));
    }
    let max_iterations = match rs.max_iterations {
        None => 100_000,
        Some(0) => return Err(src.error(&sk.key("max_iterations"), "must be at least 1")),
        Some(n) => n.min(100_000_000) as usize,
    };
    // The `fd` operator is not symmetric (its surface rows are the
    // element rows, its interior rows central differences), and
    // conjugate gradients need a symmetric one: `fd` relaxes with the
    // plain network unless the file asks otherwise.
    let method = match (rs.method, templates) {
        (Some(raw::RawMethod::Cg), _) | (None, TemplateKind::Hex) => Method::Cg,
        (Some(raw::RawMethod::Jacobi), _) | (None, TemplateKind::Fd) => Method::Jacobi,
        (Some(raw::RawMethod::Mgcg), _) => Method::MgCg,
    };
    let physics_method = match (rs.method, templates) {
        (None, TemplateKind::Hex) => Method::MgCg,
        _ => method,
    };
    Ok(SolveSection {
        solve,
        tolerance,
        max_iterations,
        method,
        physics_method,
    })
}

/// `[output]`: the VTK frames' interval (s) if given.
pub(super) fn output(src: &Source, o: &RawOutput) -> Result<(), ScenarioError> {
    if let Some(v) = o.vtk_every
        && !(v.is_finite() && v > 0.0)
    {
        return Err(src.error(
            &KeyPath::root("output").key("vtk_every"),
            format!("must be a positive time in seconds, got {v}"),
        ));
    }
    Ok(())
}

/// `[[fixed]]`: the supports.
pub(super) fn fixed(src: &Source, items: &[RawFixed]) -> Result<Vec<Placed<Fixed>>, ScenarioError> {
    let mut fixed = Vec::new();
    for (i, f) in items.iter().enumerate() {
        let key = KeyPath::item("fixed", i);
        let region = region(src, &key, f.bbox.as_ref(), f.sphere.as_ref())?;
        let comps = components(&f.components);
        if comps == Components::NONE {
            return Err(src.error(&key.key("components"), "names no component"));
        }
        fixed.push(Placed {
            item: Fixed {
                region,
                components: comps,
            },
            key,
        });
    }
    Ok(fixed)
}

/// `[[load]]`: forces (N) and tractions (Pa) over a time window (s).
pub(super) fn loads(src: &Source, items: &[RawLoad]) -> Result<Vec<Placed<Load>>, ScenarioError> {
    let mut loads = Vec::new();
    for (i, l) in items.iter().enumerate() {
        let key = KeyPath::item("load", i);
        let region = region(src, &key, l.bbox.as_ref(), l.sphere.as_ref())?;
        let kind = match (l.force, l.traction) {
            (Some(f), None) => {
                if !finite3(f) {
                    return Err(src.error(&key.key("force"), "must be finite (N)"));
                }
                LoadKind::Force(f)
            }
            (None, Some(t)) => {
                if !finite3(t) {
                    return Err(src.error(&key.key("traction"), "must be finite (Pa)"));
                }
                LoadKind::Traction(t)
            }
            (Some(_), Some(_)) => {
                return Err(src.error(&key, "give either `force` or `traction`, not both"));
            }
            (None, None) => {
                return Err(src.error(&key, "needs a `force` (N) or a `traction` (Pa)"));
            }
        };
        let start_s = l.start.unwrap_or(0.0);
        let end_s = l.end.unwrap_or(f64::INFINITY);
        if !(start_s.is_finite() && start_s >= 0.0) {
            return Err(src.error(
                &key.key("start"),
                format!("must be a time >= 0 s, got {start_s}"),
            ));
        }
        if end_s.is_nan() || end_s < start_s {
            return Err(src.error(
                &key.key("end"),
                format!("must be a time >= start ({start_s} s), got {end_s}"),
            ));
        }
        loads.push(Placed {
            item: Load {
                kind,
                region,
                start_s,
                end_s,
            },
            key,
        });
    }
    Ok(loads)
}

/// `[[displacement]]`: driven nodes (m), ramped at a speed (m/s) if given.
pub(super) fn displacements(
    src: &Source,
    items: &[RawDisplacement],
) -> Result<Vec<Placed<Displacement>>, ScenarioError> {
    let mut displacements = Vec::new();
    for (i, d) in items.iter().enumerate() {
        let key = KeyPath::item("displacement", i);
        let region = region(src, &key, d.bbox.as_ref(), d.sphere.as_ref())?;
        if !finite3(d.value) {
            return Err(src.error(&key.key("value"), "must be finite (m)"));
        }
        if let Some(v) = d.velocity
            && !(v.is_finite() && v > 0.0)
        {
            return Err(src.error(
                &key.key("velocity"),
                format!("must be a positive speed in m/s, got {v}"),
            ));
        }
        let start_s = d.start.unwrap_or(0.0);
        if !(start_s.is_finite() && start_s >= 0.0) {
            return Err(src.error(
                &key.key("start"),
                format!("must be a time >= 0 s, got {start_s}"),
            ));
        }
        let comps = components(&d.components);
        if comps == Components::NONE {
            return Err(src.error(&key.key("components"), "names no component"));
        }
        displacements.push(Placed {
            item: Displacement {
                value_m: d.value,
                velocity_m_s: d.velocity,
                start_s,
                components: comps,
                region,
            },
            key,
        });
    }
    Ok(displacements)
}

/// `[[probe]]`: named points (m) whose displacement is written.
pub(super) fn probes(
    src: &Source,
    items: &[RawProbe],
) -> Result<Vec<Placed<Probe>>, ScenarioError> {
    let mut probes: Vec<Placed<Probe>> = Vec::new();
    for (i, p) in items.iter().enumerate() {
        let key = KeyPath::item("probe", i);
        let name = p.name.trim();
        if name.is_empty() || name.contains([',', '"', '\n', '\r']) {
            return Err(src.error(
                &key.key("name"),
                "must be a non-empty name without commas, quotes or line breaks",
            ));
        }
        if probes.iter().any(|q| q.item.name == name) {
            return Err(src.error(&key.key("name"), format!("probe `{name}` is defined twice")));
        }
        if !finite3(p.at) {
            return Err(src.error(&key.key("at"), "must be a finite point (m)"));
        }
        probes.push(Placed {
            item: Probe {
                name: name.to_string(),
                at: p.at,
            },
            key,
        });
    }
    Ok(probes)
}

/// `[[region_material]]`: materials of regions or meshes, each key not
/// given taken from the scenario's `material`.
pub(super) fn region_materials(
    src: &Source,
    base: &Path,
    items: &[RawRegionMaterial],
    material: &Material,
) -> Result<Vec<Placed<RegionMaterial>>, ScenarioError> {
    let mut region_materials = Vec::new();
    for (i, r) in items.iter().enumerate() {
        let key = KeyPath::item("region_material", i);
        let shape = match (&r.mesh, r.bbox.is_some() || r.sphere.is_some()) {
            (Some(_), true) => {
                return Err(src.error(&key, "give one of `box`, `sphere` or `mesh`"));
            }
            (Some(m), false) => {
                let units = r.units.clone().unwrap_or_else(|| "m".into());
                check_units(src, &key.key("units"), &units)?;
                MaterialShape::Mesh(
                    resolve_file(src, base, &key.key("mesh"), m, "mesh file")?,
                    units,
                )
            }
            (None, _) => {
                if r.units.is_some() {
                    return Err(src.error(&key.key("units"), "`units` applies to a `mesh`"));
                }
                MaterialShape::Region(region(src, &key, r.bbox.as_ref(), r.sphere.as_ref())?)
            }
        };
        let rm = raw::RawMaterial {
            lambda: r.lambda,
            mu: r.mu,
            young: r.young,
            poisson: r.poisson,
            density: r.density,
            viscosity: r.viscosity,
        };
        let m = super::material(src, &key, &rm, Some(material))?;
        region_materials.push(Placed {
            item: RegionMaterial { shape, material: m },
            key,
        });
    }
    Ok(region_materials)
}

/// `[sweep]`: the velocities (m/s) of a sweep of the driven nodes, which
/// needs driven nodes and a dynamic solve.
pub(super) fn sweep(
    src: &Source,
    sweep: Option<&RawSweep>,
    displacements: &[Placed<Displacement>],
    dynamic: bool,
) -> Result<Option<Vec<f64>>, ScenarioError> {
    let sweep_velocities = match sweep {
        None => None,
        Some(s) => {
            let key = KeyPath::root("sweep");
            if s.velocity.is_empty() {
                return Err(src.error(&key.key("velocity"), "needs at least one velocity"));
            }
            if let Some(v) = s.velocity.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(src.error(
                    &key.key("velocity"),
                    format!("velocities must be positive speeds in m/s, got {v}"),
                ));
            }
            if displacements.is_empty() {
                return Err(src.error(&key, "a velocity sweep needs at least one [[displacement]]"));
            }
            if !dynamic {
                return Err(src.error(&key, "a velocity sweep needs [solve] kind = \"dynamic\""));
            }
            Some(s.velocity.clone())
        }
    };
    Ok(sweep_velocities)
}

/// `[haptics]`: the physics period as a whole number of time steps, which
/// needs a dynamic solve and a tool.
pub(super) fn haptics(
    src: &Source,
    haptics: Option<&RawHaptics>,
    solve: &Solve,
    has_tool: bool,
) -> Result<Option<u32>, ScenarioError> {
    let physics_period_steps = match haptics.and_then(|h| h.physics_period) {
        None => None,
        Some(p) => {
            let key = KeyPath::root("haptics").key("physics_period");
            let &Solve::Dynamic { dt_s, .. } = solve else {
                return Err(src.error(&key, "needs [solve] kind = \"dynamic\""));
            };
            if !has_tool {
                return Err(src.error(
                    &key,
                    "needs a [tool]: it sets how the tool's force is computed",
                ));
            }
            let m = p / dt_s;
            if !(p.is_finite()
                && p > 0.0
                && (m - m.round()).abs() <= 1e-6 * m.max(1.0)
                && m.round() >= 1.0
                && m.round() <= 1000.0)
            {
                return Err(src.error(
                    &key,
                    format!(
                        "must be a positive multiple of dt = {dt_s} s, at most 1000 steps (got {p})"
                    ),
                ));
            }
            Some(m.round() as u32)
        }
    };
    Ok(physics_period_steps)
}
