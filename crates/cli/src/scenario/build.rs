//! From a checked [`Scenario`] to a network with its constraints, loads and
//! probes: the part of checking that needs the grid (a region that selects
//! no node, a region material that covers no cube).

use hapticell_core::{Cnn, CnnParams, Grid, Material, NodeId, Region, SolveOptions};

use super::{Displacement, Domain, Load, LoadKind, MaterialShape, Scenario, ScenarioError};

/// A load turned into nodal forces.
#[derive(Debug, Clone)]
pub struct BuiltLoad {
    /// The load.
    pub load: Load,
    /// Nodal forces (N); a node may repeat.
    pub nodal: Vec<(NodeId, [f64; 3])>,
}

/// Driven nodes.
#[derive(Debug, Clone)]
pub struct BuiltDrive {
    /// The prescription.
    pub disp: Displacement,
    /// Its nodes.
    pub nodes: Vec<NodeId>,
}

/// A probe bound to a cell.
#[derive(Debug, Clone)]
pub struct BuiltProbe {
    /// Name.
    pub name: String,
    /// The point asked for (m).
    pub at: [f64; 3],
    /// The nearest cell.
    pub node: NodeId,
    /// Its rest position (m).
    pub node_m: [f64; 3],
}

/// The network of a scenario, ready to solve.
#[derive(Debug, Clone)]
pub struct Model {
    /// The network.
    pub cnn: Cnn<f64>,
    /// Every supported node.
    pub fixed_nodes: Vec<NodeId>,
    /// Loads.
    pub loads: Vec<BuiltLoad>,
    /// Driven nodes per `[[displacement]]`.
    pub drives: Vec<BuiltDrive>,
    /// Every driven node, once.
    pub driven: Vec<NodeId>,
    /// Probes.
    pub probes: Vec<BuiltProbe>,
    /// Solver options of the scenario.
    pub options: SolveOptions,
}

impl Model {
    /// Builds the network of `sc`.
    pub fn build(sc: &Scenario) -> Result<Self, ScenarioError> {
        let src = &sc.source;
        let grid = grid(sc)?;
        let params = CnnParams {
            templates: sc.templates,
            displacement_scale_m: sc.displacement_scale_m,
        };
        let mut cnn = Cnn::<f64>::new(grid, params)
            .map_err(|e| src.error(&super::KeyPath::root("model"), e.to_string()))?;

        let mut fixed_nodes = Vec::new();
        for f in &sc.fixed {
            let nodes = select(&cnn, &f.item.region, sc, &f.key)?;
            for &n in &nodes {
                cnn.fix(n, f.item.components, [0.0; 3]);
            }
            fixed_nodes.extend(nodes);
        }
        fixed_nodes.sort();
        fixed_nodes.dedup();

        let mut loads = Vec::new();
        for l in &sc.loads {
            let nodal = match l.item.kind {
                LoadKind::Force(f) => {
                    let nodes = select(&cnn, &l.item.region, sc, &l.key)?;
                    let share = f.map(|x| x / nodes.len() as f64);
                    nodes.into_iter().map(|n| (n, share)).collect()
                }
                LoadKind::Traction(t) => {
                    let (pairs, faces) = cnn.traction_forces(&l.item.region, t);
                    if faces == 0 {
                        return Err(src.error(
                            &l.key,
                            format!(
                                "the region selects no free boundary face ({})",
                                describe(&l.item.region)
                            ),
                        ));
                    }
                    pairs
                }
            };
            loads.push(BuiltLoad {
                load: l.item,
                nodal,
            });
        }

        let mut drives = Vec::new();
        let mut driven = Vec::new();
        for d in &sc.displacements {
            let nodes = select(&cnn, &d.item.region, sc, &d.key)?;
            driven.extend(nodes.iter().copied());
            drives.push(BuiltDrive {
                disp: d.item,
                nodes,
            });
        }
        driven.sort();
        driven.dedup();

        let h = cnn.grid().spacing_m();
        let mut probes = Vec::new();
        for p in &sc.probes {
            let node = cnn
                .nearest_cell(p.item.at)
                .ok_or_else(|| src.error(&p.key.key("at"), "the model has no cell"))?;
            let node_m = cnn.position(node);
            let dist = super::norm(std::array::from_fn(|a| node_m[a] - p.item.at[a]));
            if dist > 2.0 * h {
                return Err(src.error(
                    &p.key.key("at"),
                    format!(
                        "the nearest cell {node_m:?} is {dist:.3} m away (more than two spacings): the point lies outside the model"
                    ),
                ));
            }
            probes.push(BuiltProbe {
                name: p.item.name.clone(),
                at: p.item.at,
                node,
                node_m,
            });
        }

        let mut model = Self {
            cnn,
            fixed_nodes,
            loads,
            drives,
            driven,
            probes,
            options: SolveOptions {
                tolerance: sc.tolerance,
                max_iterations: sc.max_iterations,
                method: sc.method,
            },
        };
        model.apply(Some(0.0));
        Ok(model)
    }

    /// Sets the forces and prescribed displacements for time `t_s`; `None`
    /// is the static case: every load, every displacement at its full value.
    pub fn apply(&mut self, t_s: Option<f64>) {
        let Self {
            cnn, loads, drives, ..
        } = self;
        apply_parts(loads, drives, cnn, t_s);
    }

    /// [`Model::apply`] on another network of the same grid (the one a
    /// haptic scene owns).
    pub fn apply_on(&self, cnn: &mut Cnn<f64>, t_s: Option<f64>) {
        apply_parts(&self.loads, &self.drives, cnn, t_s);
    }

    /// The total reaction on the driven nodes of `cnn` (N): the force the
    /// drive applies to the tissue.
    pub fn drive_reaction(&self, cnn: &Cnn<f64>) -> [f64; 3] {
        cnn.total_reaction(&self.driven)
    }
}

/// Loads and prescribed displacements at `t_s` onto `cnn`.
fn apply_parts(loads: &[BuiltLoad], drives: &[BuiltDrive], cnn: &mut Cnn<f64>, t_s: Option<f64>) {
    {
        cnn.clear_forces();
        for l in loads {
            if t_s.is_none_or(|t| l.load.active_at(t)) {
                for &(n, f) in &l.nodal {
                    cnn.add_force(n, f);
                }
            }
        }
        for d in drives {
            let v = match t_s {
                None => d.disp.value_m,
                Some(t) => d.disp.value_at(t),
            };
            for &n in &d.nodes {
                cnn.fix(n, d.disp.components, v);
            }
        }
    }
}

/// The cells in a region; none is an error.
fn select(
    cnn: &Cnn<f64>,
    region: &Region,
    sc: &Scenario,
    key: &super::KeyPath,
) -> Result<Vec<NodeId>, ScenarioError> {
    let nodes = cnn.cells_in(region);
    if nodes.is_empty() {
        return Err(sc.source.error(
            key,
            format!("the region selects no node ({})", describe(region)),
        ));
    }
    Ok(nodes)
}

/// A region in words, for errors.
pub fn describe(r: &Region) -> String {
    match r {
        Region::Box { min, max } => format!("box min {min:?} max {max:?}"),
        Region::Sphere { center, radius } => format!("sphere center {center:?} radius {radius}"),
    }
}

/// The grid of a scenario: the domain, with its region materials.
pub fn grid(sc: &Scenario) -> Result<Grid, ScenarioError> {
    let src = &sc.source;
    let dk = super::KeyPath::root("domain");
    let h = sc.spacing_m;
    let base = match &sc.domain {
        Domain::Box { min, cubes } => Grid::new_box(*min, h, *cubes, sc.material)
            .map_err(|e| src.error(&dk, e.to_string()))?,
        Domain::Mesh { path, units, scale } => mesh_grid(sc, path, units, *scale)?,
        Domain::Phantom => {
            let key = dk.key("builtin");
            let nodes =
                super::memory::lattice_nodes_for_extent(hapticell_mesh::phantom::LIVER_SIZE_M, h);
            super::memory::check_fits_machine(nodes, h).map_err(|e| src.error(&key, e))?;
            hapticell_mesh::phantom::try_liver(h)
                .map_err(|e| src.error(&key, format!("cannot mesh the liver phantom: {e}")))?
                .to_grid(vec![sc.material])
                .map_err(|e| src.error(&key, e.to_string()))?
        }
    };
    if sc.region_materials.is_empty() {
        return Ok(base);
    }
    let mut materials: Vec<Material> = base.materials().to_vec();
    let mut ids: Vec<u16> = base.material_ids().to_vec();
    for rm in &sc.region_materials {
        if materials.len() >= u16::MAX as usize {
            return Err(src.error(&rm.key, "too many materials"));
        }
        let id = materials.len() as u16;
        materials.push(rm.item.material);
        let inside = shape_test(sc, &rm.item.shape, &rm.key)?;
        let mut hits = 0usize;
        for (c, a) in base.active().iter().enumerate() {
            if !a {
                continue;
            }
            let [i, j, k] = base.cube_ijk(c);
            if inside(base.cube_center(i, j, k)) {
                ids[c] = id;
                hits += 1;
            }
        }
        if hits == 0 {
            return Err(src.error(
                &rm.key,
                "the region contains no cube centre of the model, so no cube gets this material",
            ));
        }
    }
    Grid::from_parts(
        base.origin_m(),
        h,
        base.cubes(),
        base.active().to_vec(),
        ids,
        materials,
    )
    .map_err(|e| src.error(&dk, e.to_string()))
}

type Inside = Box<dyn Fn([f64; 3]) -> bool>;

fn shape_test(
    sc: &Scenario,
    shape: &MaterialShape,
    key: &super::KeyPath,
) -> Result<Inside, ScenarioError> {
    match shape {
        MaterialShape::Region(r) => {
            let r = *r;
            Ok(Box::new(move |p| r.contains(p)))
        }
        MaterialShape::Mesh(path, units) => surface_inside(sc, path, units, key),
    }
}

/// The grid of a mesh domain (the voxelizer of hapticell-mesh).
fn mesh_grid(
    sc: &Scenario,
    path: &std::path::Path,
    units: &str,
    scale: f64,
) -> Result<Grid, ScenarioError> {
    let key = super::KeyPath::root("domain").key("mesh");
    let units = hapticell_mesh::Units::parse(units)
        .ok_or_else(|| sc.source.error(&key, format!("unknown unit `{units}`")))?;
    let cannot = |e: hapticell_mesh::MeshError| {
        sc.source
            .error(&key, format!("cannot mesh {}: {e}", path.display()))
    };
    let opts = hapticell_mesh::VoxelizeOptions::default();
    // As voxelize_path, with `[domain] scale` applied to the coordinates and
    // the lattice checked against this machine's memory before voxelizing.
    let mut mesh = hapticell_mesh::read_path(path, units).map_err(cannot)?;
    if scale != 1.0 {
        mesh.scale(scale);
    }
    if let Some(bbox) = mesh.bbox() {
        let e = bbox.extent();
        eprintln!(
            "note: {}: {} after units = \"{}\" and scale {scale}",
            path.display(),
            super::extent::describe(e, units),
            units.name()
        );
        if let Some(w) = super::extent::units_warning(e, units) {
            eprintln!("warning: {}: {w}", path.display());
        }
        super::extent::check_fits(e, sc.spacing_m, units).map_err(|e| sc.source.error(&key, e))?;
    }
    let mut model = hapticell_mesh::voxelize_mesh(&mesh, sc.spacing_m, &opts).map_err(cannot)?;
    model.embed_surface(&mesh.surface()).map_err(cannot)?;
    model
        .to_grid(vec![sc.material])
        .map_err(|e| sc.source.error(&key, e.to_string()))
}

/// Point-in-closed-surface test of a mesh file.
fn surface_inside(
    sc: &Scenario,
    path: &std::path::Path,
    units: &str,
    key: &super::KeyPath,
) -> Result<Inside, ScenarioError> {
    let key = key.key("mesh");
    let units = hapticell_mesh::Units::parse(units)
        .ok_or_else(|| sc.source.error(&key, format!("unknown unit `{units}`")))?;
    let surface = hapticell_mesh::ClosedSurface::from_path(path, units).map_err(|e| {
        sc.source.error(
            &key,
            format!("cannot read a closed surface from {}: {e}", path.display()),
        )
    })?;
    Ok(Box::new(move |p| surface.contains(p)))
}
