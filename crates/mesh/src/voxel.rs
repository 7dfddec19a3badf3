//! The voxelizer: cover a mesh with cubes of edge h and keep the cubes that
//! belong to it (the paper's two steps, section 5.2).
//!
//! **Grid.** The cubes cover the mesh's bounding box: `n = ceil(extent / h)`
//! per axis, centred on the box, so a box that is a whole number of cubes
//! long is covered exactly. The kept model is then cropped to the bounding
//! box of its active cubes.
//!
//! **Tetrahedral input** ([`TetRule`]): by default a cube is kept when its
//! centre lies in a tet (closed test with a tolerance of 1e-9 of the tet's
//! size). This rule is unbiased to first order: a cube straddling the
//! surface is kept about as often as the half it covers. The alternative,
//! [`TetRule::VolumeFraction`], estimates the share of the cube covered by
//! tets from `s^3` sample points per cube (the centres of its sub-cubes of
//! edge `h / s`) and keeps it at or above a threshold.
//!
//! **Surface input**: every cube that a triangle overlaps (closed
//! triangle-box test) is a boundary cube. A face-connected flood fill from
//! outside the mesh, through non-boundary cubes, marks the outside; any
//! other region of non-boundary cubes is inside unless the parity of a
//! vertical ray through one of its cube centres says it is a cavity. A
//! boundary cube is kept by the same centre rule as tets, its centre being
//! classified by ray parity ([`BoundaryRule::CenterInside`], the default),
//! or always ([`BoundaryRule::AllTouched`], a conservative cover).
//!
//! **Islands**: groups of kept cubes that are not face-connected to the
//! largest group are reported and, unless `keep_islands`, dropped: a cube
//! attached by an edge or a corner only would be a mechanism in the CNN.

use hapticell_core::grid::check_size;
use hapticell_core::{Grid, GridError, Material, Region};

use crate::embed::SurfaceEmbedding;
use crate::geom::{Aabb, cross, dot, sub};
use crate::surface::{ClosedSurface, Columns, inside_by_parity, triangle_box_overlap};
use crate::{Mesh, MeshError, TetMesh, TriMesh};

/// How cubes are kept for a tetrahedral mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TetRule {
    /// Keep a cube whose centre lies in a tet (the default).
    CenterInTet,
    /// Keep a cube whose covered share, estimated from `samples^3` points,
    /// is at least `threshold` (0 to 1).
    VolumeFraction {
        /// Share of the cube that must be covered (0 to 1).
        threshold: f64,
        /// Sample points per axis (1 to 16).
        samples: u32,
    },
}

/// How boundary cubes (those a triangle touches) are kept for a surface mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoundaryRule {
    /// Keep a boundary cube whose centre is inside (the default).
    CenterInside,
    /// Keep every boundary cube (a conservative cover; overestimates volume).
    AllTouched,
}

/// Options of the voxelizer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoxelizeOptions {
    /// The rule for tetrahedral meshes.
    pub tet_rule: TetRule,
    /// The rule for boundary cubes of surface meshes.
    pub boundary_rule: BoundaryRule,
    /// Keep cube groups that are not face-connected to the main body.
    pub keep_islands: bool,
}

impl Default for VoxelizeOptions {
    fn default() -> Self {
        Self {
            tet_rule: TetRule::CenterInTet,
            boundary_rule: BoundaryRule::CenterInside,
            keep_islands: false,
        }
    }
}

/// What the island check found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IslandReport {
    /// Face-connected groups of cubes besides the main body.
    pub islands: usize,
    /// Cubes in those groups.
    pub island_cubes: usize,
    /// Whether they were dropped (the default) or kept.
    pub dropped: bool,
}

/// The cubic-cell model: a grid of cubes of edge `spacing_m`, the active
/// ones, a material id per cube, and optionally an embedded graphical
/// surface. Turn it into the engine's grid with [`VoxelModel::to_grid`].
#[derive(Debug, Clone, PartialEq)]
pub struct VoxelModel {
    /// Position of lattice node (0, 0, 0) (m).
    pub origin_m: [f64; 3],
    /// Cube edge h (m).
    pub spacing_m: f64,
    /// Cube counts along x, y, z.
    pub cubes: [usize; 3],
    /// Active mask, one per cube, x-fastest (`i + cx (j + cy k)`).
    pub active: Vec<bool>,
    /// Material id of every cube (indexes the material table of
    /// [`VoxelModel::to_grid`]); 0 unless a region was given another.
    pub material_ids: Vec<u16>,
    /// The embedded graphical surface, if any.
    pub embedding: Option<SurfaceEmbedding>,
    /// Volume of the input mesh (m^3), for comparison with the model's.
    pub input_volume_m3: f64,
    /// What the island check found.
    pub islands: IslandReport,
}

/// A region that gets its own material: a box, a sphere or a closed mesh.
#[derive(Debug, Clone, PartialEq)]
pub enum MaterialRegion {
    /// A box or a sphere (m).
    Simple(Region),
    /// The inside of a closed surface (m).
    Surface(ClosedSurface),
}

impl VoxelModel {
    /// Linear index of cube `(i, j, k)`.
    #[inline]
    pub fn cube_index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.cubes[0] * (j + self.cubes[1] * k)
    }

    /// Whether cube `(i, j, k)` exists and is active.
    #[inline]
    pub fn is_active(&self, i: isize, j: isize, k: isize) -> bool {
        if i < 0 || j < 0 || k < 0 {
            return false;
        }
        let (i, j, k) = (i as usize, j as usize, k as usize);
        i < self.cubes[0]
            && j < self.cubes[1]
            && k < self.cubes[2]
            && self.active[self.cube_index(i, j, k)]
    }

    /// Centre of cube `(i, j, k)` (m).
    #[inline]
    pub fn cube_center(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        let h = self.spacing_m;
        [
            self.origin_m[0] + (i as f64 + 0.5) * h,
            self.origin_m[1] + (j as f64 + 0.5) * h,
            self.origin_m[2] + (k as f64 + 0.5) * h,
        ]
    }

    /// Number of active cubes.
    pub fn active_count(&self) -> usize {
        self.active.iter().filter(|&&a| a).count()
    }

    /// Number of CNN cells: lattice nodes that are a corner of an active cube.
    pub fn cell_count(&self) -> usize {
        let [cx, cy, cz] = self.cubes;
        let (nx, ny) = (cx + 1, cy + 1);
        let mut node = vec![false; nx * ny * (cz + 1)];
        for k in 0..cz {
            for j in 0..cy {
                for i in 0..cx {
                    if self.active[i + cx * (j + cy * k)] {
                        for d in 0..8 {
                            let (a, b, c) = (i + (d & 1), j + ((d >> 1) & 1), k + (d >> 2));
                            node[a + nx * (b + ny * c)] = true;
                        }
                    }
                }
            }
        }
        node.iter().filter(|&&n| n).count()
    }

    /// Volume of the active cubes (m^3).
    pub fn model_volume_m3(&self) -> f64 {
        self.active_count() as f64 * self.spacing_m.powi(3)
    }

    /// The engine's grid with this mask and these material ids, and the given
    /// material table (`materials[id]` for each cube's id).
    pub fn to_grid(&self, materials: Vec<Material>) -> Result<Grid, GridError> {
        check_size(self.cubes)?;
        Grid::from_parts(
            self.origin_m,
            self.spacing_m,
            self.cubes,
            self.active.clone(),
            self.material_ids.clone(),
            materials,
        )
    }

    /// Gives every active cube whose centre lies in `region` material `id`;
    /// returns how many cubes it changed (0 is allowed here; the scenario
    /// decides whether an empty region is an error).
    pub fn assign_material(&mut self, region: &MaterialRegion, id: u16) -> usize {
        let [cx, cy, cz] = self.cubes;
        let inside_mesh = match region {
            MaterialRegion::Surface(s) => {
                Some(s.cube_centres_inside(self.origin_m, self.spacing_m, self.cubes))
            }
            MaterialRegion::Simple(_) => None,
        };
        let mut changed = 0;
        for k in 0..cz {
            for j in 0..cy {
                for i in 0..cx {
                    let c = self.cube_index(i, j, k);
                    if !self.active[c] {
                        continue;
                    }
                    let inside = match (region, &inside_mesh) {
                        (_, Some(m)) => m[c],
                        (MaterialRegion::Simple(r), None) => r.contains(self.cube_center(i, j, k)),
                        (MaterialRegion::Surface(_), None) => false,
                    };
                    if inside && self.material_ids[c] != id {
                        self.material_ids[c] = id;
                        changed += 1;
                    }
                }
            }
        }
        changed
    }

    /// Ties every vertex of `surface` to an active cube (see
    /// [`SurfaceEmbedding::new`]) and stores the embedding in the model.
    pub fn embed_surface(&mut self, surface: &TriMesh) -> Result<(), MeshError> {
        self.embedding = Some(SurfaceEmbedding::new(self, surface, None)?);
        Ok(())
    }
}

/// The grid that covers a bounding box with cubes of edge `h`: origin and
/// cube counts. Refuses a grid beyond the engine's size limit before anything
/// is allocated.
pub fn cover_grid(
    bbox: &Aabb,
    spacing_m: f64,
    pad: usize,
) -> Result<([f64; 3], [usize; 3]), MeshError> {
    if !(spacing_m.is_finite() && spacing_m > 0.0) {
        return Err(MeshError::Spacing(spacing_m));
    }
    let e = bbox.extent();
    let mut n = [0usize; 3];
    let mut origin = [0.0; 3];
    for a in 0..3 {
        let cells = (e[a] / spacing_m * (1.0 - 1e-9)).ceil().max(1.0);
        if !cells.is_finite() || cells >= 1e9 {
            return Err(GridError::TooLarge {
                cubes: [usize::MAX; 3],
                nodes: u128::MAX,
                estimate_mb: u128::MAX,
                limit: hapticell_core::grid::MAX_LATTICE_NODES,
            }
            .into());
        }
        n[a] = cells as usize + 2 * pad;
        origin[a] = bbox.min[a] - (cells * spacing_m - e[a]) / 2.0 - pad as f64 * spacing_m;
    }
    check_size(n)?;
    Ok((origin, n))
}

/// Voxelizes a mesh (m) at spacing `spacing_m` (m). See the module docs for
/// the rules. `progress` is called with the fraction done (0 to 1).
pub fn voxelize_mesh_with_progress(
    mesh: &Mesh,
    spacing_m: f64,
    opts: &VoxelizeOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<VoxelModel, MeshError> {
    mesh.validate()?;
    if let Mesh::Surface(s) = mesh {
        s.check_closed()?;
    }
    let bbox = mesh.bbox().ok_or(MeshError::NoElements("vertices"))?;
    let input_volume_m3 = mesh.volume();
    if !input_volume_m3.is_finite() {
        // Finite coordinates near 1e100 or beyond overflow the volume sum
        // (found by fuzzing: a model saved from it would not read back).
        return Err(MeshError::Invalid(format!(
            "the mesh's volume is {input_volume_m3} m^3 (coordinates too large to compute with)"
        )));
    }
    let (origin, cubes) = cover_grid(&bbox, spacing_m, 0)?;
    let active = match mesh {
        Mesh::Tet(t) => match opts.tet_rule {
            TetRule::CenterInTet => {
                let mut m = vec![false; cubes.iter().product()];
                mark_centres_in_tets(t, origin, spacing_m, cubes, &mut m, progress);
                m
            }
            TetRule::VolumeFraction { threshold, samples } => {
                if !(0.0..=1.0).contains(&threshold) {
                    return Err(MeshError::Invalid(format!(
                        "volume fraction threshold {threshold} is outside 0..1"
                    )));
                }
                if !(1..=16).contains(&samples) {
                    return Err(MeshError::Invalid(format!(
                        "{samples} samples per axis is outside 1..16"
                    )));
                }
                fraction_rule(t, origin, spacing_m, cubes, threshold, samples, progress)?
            }
        },
        Mesh::Surface(s) => surface_rule(s, &bbox, spacing_m, opts.boundary_rule, progress)?,
    };
    progress(1.0);
    finish(
        active,
        origin,
        spacing_m,
        cubes,
        input_volume_m3,
        opts.keep_islands,
        &bbox,
    )
}

/// [`voxelize_mesh_with_progress`] without progress reports.
pub fn voxelize_mesh(
    mesh: &Mesh,
    spacing_m: f64,
    opts: &VoxelizeOptions,
) -> Result<VoxelModel, MeshError> {
    voxelize_mesh_with_progress(mesh, spacing_m, opts, &mut |_| {})
}

fn mark_centres_in_tets(
    t: &TetMesh,
    origin: [f64; 3],
    h: f64,
    cubes: [usize; 3],
    mask: &mut [bool],
    progress: &mut dyn FnMut(f64),
) {
    let [cx, cy, _] = cubes;
    let nt = t.tets.len();
    for (ti, tet) in t.tets.iter().enumerate() {
        if ti % 4096 == 0 {
            progress(0.9 * ti as f64 / nt as f64);
        }
        let p = tet.map(|v| t.positions[v as usize]);
        let a = sub(p[1], p[0]);
        let b = sub(p[2], p[0]);
        let c = sub(p[3], p[0]);
        let bc = cross(b, c);
        let det = dot(a, bc);
        let size = [a, b, c].iter().map(|v| dot(*v, *v)).fold(0.0, f64::max);
        if det.abs() <= 1e-14 * size.powf(1.5) || !det.is_finite() {
            continue; // a flat tet covers no volume
        }
        let eps = 1e-9;
        let mut range = [(0usize, 0usize); 3];
        let mut empty = false;
        for ax in 0..3 {
            let lo = p.iter().map(|q| q[ax]).fold(f64::INFINITY, f64::min);
            let hi = p.iter().map(|q| q[ax]).fold(f64::NEG_INFINITY, f64::max);
            let i0 = ((lo - origin[ax]) / h - 0.5 - eps).ceil().max(0.0);
            let i1 = ((hi - origin[ax]) / h - 0.5 + eps).floor();
            if i1 < i0 || i1 < 0.0 {
                empty = true;
                break;
            }
            range[ax] = (i0 as usize, (i1 as usize).min(cubes[ax] - 1));
        }
        if empty {
            continue;
        }
        let ca = cross(c, a);
        let ab = cross(a, b);
        for k in range[2].0..=range[2].1 {
            for j in range[1].0..=range[1].1 {
                for i in range[0].0..=range[0].1 {
                    let q = [
                        origin[0] + (i as f64 + 0.5) * h,
                        origin[1] + (j as f64 + 0.5) * h,
                        origin[2] + (k as f64 + 0.5) * h,
                    ];
                    let r = sub(q, p[0]);
                    let l1 = dot(r, bc) / det;
                    let l2 = dot(r, ca) / det;
                    let l3 = dot(r, ab) / det;
                    let l0 = 1.0 - l1 - l2 - l3;
                    if l0 >= -eps && l1 >= -eps && l2 >= -eps && l3 >= -eps {
                        mask[i + cx * (j + cy * k)] = true;
                    }
                }
            }
        }
    }
}

fn fraction_rule(
    t: &TetMesh,
    origin: [f64; 3],
    h: f64,
    cubes: [usize; 3],
    threshold: f64,
    s: u32,
    progress: &mut dyn FnMut(f64),
) -> Result<Vec<bool>, MeshError> {
    let s = s as usize;
    let fine = [cubes[0] * s, cubes[1] * s, cubes[2] * s];
    check_size(fine)?;
    let mut fmask = vec![false; fine.iter().product()];
    mark_centres_in_tets(t, origin, h / s as f64, fine, &mut fmask, progress);
    let [cx, cy, cz] = cubes;
    let mut out = vec![false; cx * cy * cz];
    let need = threshold * (s * s * s) as f64;
    for k in 0..cz {
        for j in 0..cy {
            for i in 0..cx {
                let mut n = 0usize;
                for kk in 0..s {
                    for jj in 0..s {
                        let row = (j * s + jj) * fine[0] + (k * s + kk) * fine[0] * fine[1];
                        for ii in 0..s {
                            n += fmask[row + i * s + ii] as usize;
                        }
                    }
                }
                out[i + cx * (j + cy * k)] = n > 0 && n as f64 >= need;
            }
        }
    }
    Ok(out)
}

const UNKNOWN: u8 = 0;
const BOUNDARY: u8 = 1;
const OUTSIDE: u8 = 2;
const INSIDE: u8 = 3;

fn surface_rule(
    s: &TriMesh,
    bbox: &Aabb,
    h: f64,
    rule: BoundaryRule,
    progress: &mut dyn FnMut(f64),
) -> Result<Vec<bool>, MeshError> {
    // A working grid with two layers of padding: the outer layer never
    // touches the surface, so the flood fill has a clean start.
    const PAD: usize = 2;
    let (wo, w) = cover_grid(bbox, h, PAD)?;
    let [wx, wy, wz] = w;
    let idx = |i: usize, j: usize, k: usize| i + wx * (j + wy * k);
    let mut state = vec![UNKNOWN; wx * wy * wz];
    // 1. Boundary cubes.
    mark_boundary(s, wo, w, h, &mut state, progress);
    progress(0.5);
    // 2. Flood fill from the corner (the outer padding layer is outside).
    let cols = Columns::new(s, [wo[0], wo[1]], h, wx, wy);
    let mut stack: Vec<usize> = Vec::new();
    let mut zs = Vec::new();
    let fill = |state: &mut Vec<u8>, seed: usize, value: u8, stack: &mut Vec<usize>| {
        flood_fill(state, w, seed, value, stack)
    };
    fill(&mut state, 0, OUTSIDE, &mut stack);
    progress(0.7);
    // 3. Other regions of non-boundary cubes: inside, or a cavity.
    for c in 0..state.len() {
        if state[c] == UNKNOWN {
            let i = c % wx;
            let j = (c / wx) % wy;
            let k = c / (wx * wy);
            cols.crossings(i, j, &mut zs);
            let z = wo[2] + (k as f64 + 0.5) * h;
            let v = if inside_by_parity(&zs, z) {
                INSIDE
            } else {
                OUTSIDE
            };
            fill(&mut state, c, v, &mut stack);
        }
    }
    progress(0.8);
    // 4. Boundary cubes by their centre, column by column.
    if rule == BoundaryRule::CenterInside {
        for j in 0..wy {
            for i in 0..wx {
                let mut have = false;
                for k in 0..wz {
                    if state[idx(i, j, k)] == BOUNDARY {
                        if !have {
                            cols.crossings(i, j, &mut zs);
                            have = true;
                        }
                        let z = wo[2] + (k as f64 + 0.5) * h;
                        state[idx(i, j, k)] = if inside_by_parity(&zs, z) {
                            INSIDE
                        } else {
                            OUTSIDE
                        };
                    }
                }
            }
        }
    }
    // 5. Crop the padding away.
    let n = [wx - 2 * PAD, wy - 2 * PAD, wz - 2 * PAD];
    let mut out = vec![false; n[0] * n[1] * n[2]];
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let st = state[idx(i + PAD, j + PAD, k + PAD)];
                out[i + n[0] * (j + n[1] * k)] = st == INSIDE || st == BOUNDARY;
            }
        }
    }
    Ok(out)
}

/// Marks the working grid's cubes that a triangle of `s` touches as
/// [`BOUNDARY`]: the closed triangle-cube overlap, a hair larger than the
/// cube so that rounding cannot open a gap. The grid starts at `wo` (m),
/// `w` cubes of edge `h` (m).
fn mark_boundary(
    s: &TriMesh,
    wo: [f64; 3],
    w: [usize; 3],
    h: f64,
    state: &mut [u8],
    progress: &mut dyn FnMut(f64),
) {
    let [wx, wy, _] = w;
    let idx = |i: usize, j: usize, k: usize| i + wx * (j + wy * k);
    let half = 0.5 * h * (1.0 + 1e-9);
    let nt = s.triangles.len();
    for (ti, t) in s.triangles.iter().enumerate() {
        if ti % 4096 == 0 {
            progress(0.5 * ti as f64 / nt as f64);
        }
        let p = t.map(|v| s.positions[v as usize]);
        let mut r = [(0usize, 0usize); 3];
        for ax in 0..3 {
            let lo = p[0][ax].min(p[1][ax]).min(p[2][ax]);
            let hi = p[0][ax].max(p[1][ax]).max(p[2][ax]);
            let i0 = (((lo - wo[ax]) / h) - 1e-7).floor().max(0.0) as usize;
            let i1 = ((((hi - wo[ax]) / h) + 1e-7).floor().max(0.0) as usize).min(w[ax] - 1);
            r[ax] = (i0.min(w[ax] - 1), i1);
        }
        for k in r[2].0..=r[2].1 {
            for j in r[1].0..=r[1].1 {
                for i in r[0].0..=r[0].1 {
                    let c = idx(i, j, k);
                    if state[c] == BOUNDARY {
                        continue;
                    }
                    let centre = [
                        wo[0] + (i as f64 + 0.5) * h,
                        wo[1] + (j as f64 + 0.5) * h,
                        wo[2] + (k as f64 + 0.5) * h,
                    ];
                    if triangle_box_overlap(centre, half, p[0], p[1], p[2]) {
                        state[c] = BOUNDARY;
                    }
                }
            }
        }
    }
}

/// Gives `value` to `seed` and every [`UNKNOWN`] cube face-connected to it
/// through unknown cubes, in the working grid of `w` cubes (`stack` is
/// scratch).
fn flood_fill(state: &mut [u8], w: [usize; 3], seed: usize, value: u8, stack: &mut Vec<usize>) {
    state[seed] = value;
    stack.push(seed);
    while let Some(c) = stack.pop() {
        face_neighbours(c, w, |n| {
            if state[n] == UNKNOWN {
                state[n] = value;
                stack.push(n);
            }
        });
    }
}

/// Calls `visit` with each face neighbour of cube `c` in a grid of `dims`
/// cubes (x fastest).
fn face_neighbours(c: usize, dims: [usize; 3], mut visit: impl FnMut(usize)) {
    let [nx, ny, nz] = dims;
    let (i, j, k) = (c % nx, (c / nx) % ny, c / (nx * ny));
    if i > 0 {
        visit(c - 1);
    }
    if i + 1 < nx {
        visit(c + 1);
    }
    if j > 0 {
        visit(c - nx);
    }
    if j + 1 < ny {
        visit(c + nx);
    }
    if k > 0 {
        visit(c - nx * ny);
    }
    if k + 1 < nz {
        visit(c + nx * ny);
    }
}

/// Face-connected components of the mask: (label per cube, 0 = inactive;
/// size of each label, index 0 unused).
fn components(active: &[bool], cubes: [usize; 3]) -> (Vec<u32>, Vec<usize>) {
    let mut label = vec![0u32; active.len()];
    let mut sizes = vec![0usize];
    let mut stack = Vec::new();
    for seed in 0..active.len() {
        if !active[seed] || label[seed] != 0 {
            continue;
        }
        let l = sizes.len() as u32;
        let mut size = 0;
        label[seed] = l;
        stack.push(seed);
        while let Some(c) = stack.pop() {
            size += 1;
            face_neighbours(c, cubes, |n| {
                if active[n] && label[n] == 0 {
                    label[n] = l;
                    stack.push(n);
                }
            });
        }
        sizes.push(size);
    }
    (label, sizes)
}

fn finish(
    mut active: Vec<bool>,
    origin: [f64; 3],
    h: f64,
    cubes: [usize; 3],
    input_volume_m3: f64,
    keep_islands: bool,
    bbox: &Aabb,
) -> Result<VoxelModel, MeshError> {
    let (label, sizes) = components(&active, cubes);
    if sizes.len() < 2 {
        return Err(MeshError::NoActiveCube {
            spacing_m: h,
            extent_m: bbox.extent(),
        });
    }
    // The main body: the largest group (the first found on a tie).
    let main = (1..sizes.len()).fold(1, |b, l| if sizes[l] > sizes[b] { l } else { b }) as u32;
    let islands = IslandReport {
        islands: sizes.len() - 2,
        island_cubes: sizes.iter().sum::<usize>() - sizes[main as usize],
        dropped: !keep_islands,
    };
    if !keep_islands {
        for (a, &l) in active.iter_mut().zip(&label) {
            if l != main {
                *a = false;
            }
        }
    }
    // Crop to the active cubes.
    let [cx, cy, cz] = cubes;
    let mut lo = [usize::MAX; 3];
    let mut hi = [0usize; 3];
    for k in 0..cz {
        for j in 0..cy {
            for i in 0..cx {
                if active[i + cx * (j + cy * k)] {
                    for (a, v) in [i, j, k].into_iter().enumerate() {
                        lo[a] = lo[a].min(v);
                        hi[a] = hi[a].max(v);
                    }
                }
            }
        }
    }
    let n = [hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1];
    let mut cropped = vec![false; n[0] * n[1] * n[2]];
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                cropped[i + n[0] * (j + n[1] * k)] =
                    active[(i + lo[0]) + cx * ((j + lo[1]) + cy * (k + lo[2]))];
            }
        }
    }
    let count = cropped.len();
    Ok(VoxelModel {
        origin_m: [
            origin[0] + lo[0] as f64 * h,
            origin[1] + lo[1] as f64 * h,
            origin[2] + lo[2] as f64 * h,
        ],
        spacing_m: h,
        cubes: n,
        active: cropped,
        material_ids: vec![0; count],
        embedding: None,
        input_volume_m3,
        islands,
    })
}
