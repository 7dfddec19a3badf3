//! CNN templates: the 3x3x3-neighbour x (3x3 component) blocks that couple a
//! cell to its neighbours.
//!
//! A template is `[[f64; 9]; 27]`: entry `o = (ox+1) + 3 (oy+1) + 9 (oz+1)`
//! for the neighbour at offset `(ox, oy, oz)`, each a row-major 3x3 block
//! `K[a][b]` giving force component `a` at the cell per unit displacement
//! component `b` of the neighbour. Templates are in force units (N/m): the
//! operator `(K u)_i = sum_o K_o u_(i+o)` is the nodal elastic force, so the
//! same blocks serve the static solve, the dynamic step and the reaction
//! forces.
//!
//! Two builders:
//!
//! * [`TemplateKind::Hex`] (default): the rows of the global stiffness matrix
//!   of trilinear hexahedra (2x2x2 Gauss), assembled from the node's active
//!   cubes with each cube's own material. Traction-free at free surfaces by
//!   construction; exact for linear displacement fields (patch test).
//! * [`TemplateKind::Fd`]: the paper's central differences (eq. 7-8) of the
//!   Navier-Cauchy operator, `K = -h^3 [(lambda + mu) grad div + mu lap]`,
//!   at every *interior* cell (all eight cubes active, one material). At
//!   surface cells and at material interfaces central differences need
//!   nodes outside the body, so there (and only there) the `fd` builder
//!   uses the element-consistent row, which makes the free surface
//!   traction-free. Both are consistent discretisations of the same
//!   equations, so `fd` converges to `hex` as `h` shrinks.
//!
//! The viscous (Kelvin-Voigt) templates have the same structure with the
//! viscous Lame pair `(b, mu_v)`; the lumped mass of a cell is
//! `sum over its active cubes of rho h^3 / 8`.
//!
//! A node's template depends only on which of its eight cubes are active and
//! their materials, so a model has few distinct templates (a uniform box has
//! 27 kinds of node); [`TemplateSet`] stores each once and gives every node
//! an id.

use std::collections::HashMap;

use crate::grid::Grid;
use crate::material::Material;

/// Number of neighbours in a 3x3x3 template (the cell itself included).
pub const NEIGHBOURS: usize = 27;
/// Index of the cell itself in a template.
pub const CENTER: usize = 13;

/// One template: 27 neighbour blocks of 3x3 components.
pub type Template = [[f64; 9]; NEIGHBOURS];

/// The template entry index of offset `(ox, oy, oz)`, each in `-1..=1`.
#[inline]
pub const fn offset_index(ox: i32, oy: i32, oz: i32) -> usize {
    ((ox + 1) + 3 * (oy + 1) + 9 * (oz + 1)) as usize
}

/// The offset `(ox, oy, oz)` of template entry `o`.
#[inline]
pub const fn index_offset(o: usize) -> [i32; 3] {
    [
        (o % 3) as i32 - 1,
        ((o / 3) % 3) as i32 - 1,
        (o / 9) as i32 - 1,
    ]
}

/// Which discretisation builds the templates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TemplateKind {
    /// Trilinear hexahedral element stiffness (the default).
    #[default]
    Hex,
    /// The paper's central finite differences (interior cells).
    Fd,
}

impl TemplateKind {
    /// Parses `"hex"` or `"fd"`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "hex" => Some(Self::Hex),
            "fd" => Some(Self::Fd),
            _ => None,
        }
    }
    /// The name used in scenarios.
    pub fn name(self) -> &'static str {
        match self {
            Self::Hex => "hex",
            Self::Fd => "fd",
        }
    }
}

/// Unit element matrices of a trilinear hexahedron of edge 1:
/// `K_e = h (lambda * LAMBDA + mu * MU)` for a cube of edge `h`.
///
/// Local node `a = ax + 2 ay + 4 az` sits at corner `(ax, ay, az)`; blocks
/// are `[a][b]` row-major 3x3.
#[derive(Debug, Clone)]
pub struct HexElement {
    /// The coefficient matrix of lambda, `[a][b][3x3]`.
    pub lambda: [[[f64; 9]; 8]; 8],
    /// The coefficient matrix of mu, `[a][b][3x3]`.
    pub mu: [[[f64; 9]; 8]; 8],
}

impl HexElement {
    /// Integrates the unit element with 2x2x2 Gauss points.
    ///
    /// `K_ab^ij = int lambda d_i N_a d_j N_b + mu (delta_ij grad N_a . grad N_b
    /// + d_j N_a d_i N_b) dV`.
    pub fn unit() -> Self {
        let g = [0.5 - 0.5 / 3f64.sqrt(), 0.5 + 0.5 / 3f64.sqrt()];
        let mut lambda = [[[0.0; 9]; 8]; 8];
        let mut mu = [[[0.0; 9]; 8]; 8];
        let w = 1.0 / 8.0;
        for &z in &g {
            for &y in &g {
                for &x in &g {
                    let p = [x, y, z];
                    let grads: Vec<[f64; 3]> = (0..8).map(|a| shape_grad(a, p)).collect();
                    for a in 0..8 {
                        for b in 0..8 {
                            let ga = grads[a];
                            let gb = grads[b];
                            let dot = ga[0] * gb[0] + ga[1] * gb[1] + ga[2] * gb[2];
                            for i in 0..3 {
                                for j in 0..3 {
                                    lambda[a][b][3 * i + j] += w * ga[i] * gb[j];
                                    let d = if i == j { dot } else { 0.0 };
                                    mu[a][b][3 * i + j] += w * (d + ga[j] * gb[i]);
                                }
                            }
                        }
                    }
                }
            }
        }
        Self { lambda, mu }
    }
}

/// Gradient of trilinear shape function `a` at `p` in the unit cube.
fn shape_grad(a: usize, p: [f64; 3]) -> [f64; 3] {
    let c = [a & 1, (a >> 1) & 1, (a >> 2) & 1];
    let f = |axis: usize| -> f64 { if c[axis] == 1 { p[axis] } else { 1.0 - p[axis] } };
    let df = |axis: usize| -> f64 { if c[axis] == 1 { 1.0 } else { -1.0 } };
    [
        df(0) * f(1) * f(2),
        f(0) * df(1) * f(2),
        f(0) * f(1) * df(2),
    ]
}

/// The cube materials around a node: one entry per cube `dx + 2 dy + 4 dz`
/// (see [`Grid::node_cube_pattern`]), `u16::MAX` where the cube is inactive.
pub type TemplateKey = [u16; 8];

/// Sentinel in a [`TemplateKey`] for an inactive cube.
pub const NO_CUBE: u16 = u16::MAX;

/// Every distinct template of a grid, and which one each node uses.
#[derive(Debug, Clone)]
pub struct TemplateSet {
    /// The builder used.
    pub kind: TemplateKind,
    /// Elastic stiffness templates (N/m). Entry 0 is the zero template of
    /// nodes that are not cells.
    pub elastic: Vec<Template>,
    /// Viscous templates (N s/m), same indexing.
    pub viscous: Vec<Template>,
    /// Lumped mass of a node using this template (kg).
    pub mass_kg: Vec<f64>,
    /// The key each template was built from.
    pub keys: Vec<TemplateKey>,
    /// Template id of every grid node (grid node order).
    pub node_template: Vec<u32>,
}

impl TemplateSet {
    /// Builds the templates of `grid` with the given builder.
    pub fn build(grid: &Grid, kind: TemplateKind) -> Self {
        let element = HexElement::unit();
        let h = grid.spacing_m();
        let mats = grid.materials();
        let n = grid.nodes();
        let mut map: HashMap<TemplateKey, u32> = HashMap::new();
        let mut set = Self {
            kind,
            elastic: vec![[[0.0; 9]; NEIGHBOURS]],
            viscous: vec![[[0.0; 9]; NEIGHBOURS]],
            mass_kg: vec![0.0],
            keys: vec![[NO_CUBE; 8]],
            node_template: vec![0; grid.node_count()],
        };
        map.insert([NO_CUBE; 8], 0);
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let mut key = [NO_CUBE; 8];
                    for (c, slot) in key.iter_mut().enumerate() {
                        let (dx, dy, dz) =
                            ((c & 1) as isize, ((c >> 1) & 1) as isize, (c >> 2) as isize);
                        if let Some(m) = grid.cube_material(
                            i as isize - 1 + dx,
                            j as isize - 1 + dy,
                            k as isize - 1 + dz,
                        ) {
                            *slot = m;
                        }
                    }
                    let id = *map.entry(key).or_insert_with(|| {
                        let (e, v, m) = build_template(&key, kind, mats, h, &element);
                        set.elastic.push(e);
                        set.viscous.push(v);
                        set.mass_kg.push(m);
                        set.keys.push(key);
                        (set.elastic.len() - 1) as u32
                    });
                    set.node_template[grid.node_index(i, j, k)] = id;
                }
            }
        }
        set
    }

    /// Number of distinct templates (the zero template included).
    pub fn len(&self) -> usize {
        self.elastic.len()
    }

    /// Whether there is no template but the zero one.
    pub fn is_empty(&self) -> bool {
        self.elastic.len() <= 1
    }
}

/// Builds the (elastic, viscous, mass) template of one key.
fn build_template(
    key: &TemplateKey,
    kind: TemplateKind,
    mats: &[Material],
    h: f64,
    element: &HexElement,
) -> (Template, Template, f64) {
    let mut mass = 0.0;
    for &m in key.iter().filter(|&&m| m != NO_CUBE) {
        mass += mats[m as usize].density_kg_m3 * h * h * h / 8.0;
    }
    let uniform = key[0] != NO_CUBE && key.iter().all(|&m| m == key[0]);
    if kind == TemplateKind::Fd && uniform {
        let m = mats[key[0] as usize];
        let e = fd_template(m.lambda_pa, m.mu_pa, h);
        let v = fd_template(m.viscous_lambda_pa_s(), m.viscous_mu_pa_s(), h);
        return (e, v, mass);
    }
    let mut e = [[0.0; 9]; NEIGHBOURS];
    let mut v = [[0.0; 9]; NEIGHBOURS];
    for (c, &m) in key.iter().enumerate() {
        if m == NO_CUBE {
            continue;
        }
        let mat = mats[m as usize];
        let (lam, mu) = (mat.lambda_pa, mat.mu_pa);
        let (lv, mv) = (mat.viscous_lambda_pa_s(), mat.viscous_mu_pa_s());
        // Cube c = (dx, dy, dz) lies at offset (dx - 1, dy - 1, dz - 1); the
        // node is its local corner (1 - dx, 1 - dy, 1 - dz).
        let d = [c & 1, (c >> 1) & 1, c >> 2];
        let a = (1 - d[0]) + 2 * (1 - d[1]) + 4 * (1 - d[2]);
        let ac = [(1 - d[0]) as i32, (1 - d[1]) as i32, (1 - d[2]) as i32];
        for b in 0..8 {
            let bc = [(b & 1) as i32, ((b >> 1) & 1) as i32, (b >> 2) as i32];
            let o = offset_index(bc[0] - ac[0], bc[1] - ac[1], bc[2] - ac[2]);
            for q in 0..9 {
                e[o][q] += h * (lam * element.lambda[a][b][q] + mu * element.mu[a][b][q]);
                v[o][q] += h * (lv * element.lambda[a][b][q] + mv * element.mu[a][b][q]);
            }
        }
    }
    clean(&mut e);
    clean(&mut v);
    (e, v, mass)
}

/// Relative size below which an assembled template entry is roundoff of an
/// exact zero (the element integrals are sums of O(1) terms).
pub const ROUNDOFF: f64 = 1e-12;

/// Sets the roundoff entries (below [`ROUNDOFF`] times the largest entry)
/// to exact zeros. They carry no physics, and multiplied by a decaying
/// state they reach the subnormal range first, where arithmetic is up to two
/// orders of magnitude slower.
fn clean(t: &mut Template) {
    let max = t.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    for x in t.iter_mut().flatten() {
        if x.abs() < ROUNDOFF * max {
            *x = 0.0;
        }
    }
}

/// The central-difference template `-h^3 [(l + m) grad div + m lap]`
/// (paper eq. 7-8) for Lame pair `(l, m)` at spacing `h`.
pub fn fd_template(l: f64, m: f64, h: f64) -> Template {
    let mut t = [[0.0; 9]; NEIGHBOURS];
    let s = h; // h^3 / h^2
    for a in 0..3 {
        // mu * laplacian(u_a)
        t[CENTER][3 * a + a] += 6.0 * m * s;
        for axis in 0..3 {
            let mut off = [0i32; 3];
            off[axis] = 1;
            t[offset_index(off[0], off[1], off[2])][3 * a + a] -= m * s;
            off[axis] = -1;
            t[offset_index(off[0], off[1], off[2])][3 * a + a] -= m * s;
        }
        // (lambda + mu) d_a d_b u_b
        for b in 0..3 {
            if a == b {
                t[CENTER][3 * a + a] += 2.0 * (l + m) * s;
                let mut off = [0i32; 3];
                off[a] = 1;
                t[offset_index(off[0], off[1], off[2])][3 * a + a] -= (l + m) * s;
                off[a] = -1;
                t[offset_index(off[0], off[1], off[2])][3 * a + a] -= (l + m) * s;
            } else {
                for (sa, sb, sign) in [(1, 1, 1.0), (1, -1, -1.0), (-1, 1, -1.0), (-1, -1, 1.0)] {
                    let mut off = [0i32; 3];
                    off[a] = sa;
                    off[b] = sb;
                    t[offset_index(off[0], off[1], off[2])][3 * a + b] -= sign * (l + m) * s / 4.0;
                }
            }
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn apply_linear(t: &Template, grad: [[f64; 3]; 3]) -> [f64; 3] {
        // force at the centre for u(x) = grad x (h = 1 offsets)
        let mut f = [0.0; 3];
        for (o, block) in t.iter().enumerate() {
            let off = index_offset(o);
            let u: Vec<f64> = (0..3)
                .map(|a| (0..3).map(|b| grad[a][b] * off[b] as f64).sum())
                .collect();
            for a in 0..3 {
                for b in 0..3 {
                    f[a] += block[3 * a + b] * u[b];
                }
            }
        }
        f
    }

    #[test]
    fn element_is_symmetric_and_translation_free() {
        let e = HexElement::unit();
        for a in 0..8 {
            for b in 0..8 {
                for i in 0..3 {
                    for j in 0..3 {
                        assert!(
                            (e.lambda[a][b][3 * i + j] - e.lambda[b][a][3 * j + i]).abs() < 1e-14
                        );
                        assert!((e.mu[a][b][3 * i + j] - e.mu[b][a][3 * j + i]).abs() < 1e-14);
                    }
                }
            }
            for q in 0..9 {
                let s: f64 = (0..8).map(|b| e.lambda[a][b][q] + e.mu[a][b][q]).sum();
                assert!(s.abs() < 1e-14);
            }
        }
    }

    #[test]
    fn interior_templates_annihilate_linear_fields() {
        let m = Material::liver();
        let g = Grid::new_box([0.0; 3], 1.0, [2, 2, 2], m).unwrap();
        for kind in [TemplateKind::Hex, TemplateKind::Fd] {
            let set = TemplateSet::build(&g, kind);
            let t = &set.elastic[set.node_template[g.node_index(1, 1, 1)] as usize];
            let grad = [[0.1, 0.2, -0.3], [0.05, -0.1, 0.4], [0.3, 0.2, 0.1]];
            for f in apply_linear(t, grad) {
                assert!(f.abs() < 1e-9, "{kind:?}: {f}");
            }
        }
    }

    #[test]
    fn uniform_box_has_27_node_kinds() {
        let g = Grid::new_box([0.0; 3], 0.1, [10, 10, 5], Material::liver()).unwrap();
        let set = TemplateSet::build(&g, TemplateKind::Hex);
        assert_eq!(set.len(), 28);
        let total_mass: f64 = set
            .node_template
            .iter()
            .map(|&t| set.mass_kg[t as usize])
            .sum();
        assert!((total_mass - 500.0).abs() < 1e-9);
    }
}
