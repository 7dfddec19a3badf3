//! Static validation of the engine against mechanics:
//! the patch test, an independent finite-element solve, the uniaxial bar,
//! fd versus hex convergence, the cantilever, support reactions, and the
//! plain CNN (Jacobi) relaxation against conjugate gradients.
//!
//! The numbers these tests print are collected in `docs/validation.md`
//! (run with `--nocapture` to see them).

// Index loops over components and Voigt rows mirror the formulas.
#![allow(clippy::needless_range_loop)]

use hapticell_core::{
    Cnn, CnnParams, Components, Grid, Material, Method, NodeId, Region, SolveOptions, TemplateKind,
};

/// A box of `cubes` at spacing `h` with its origin at 0.
fn box_cnn<T: hapticell_core::Real>(
    h: f64,
    cubes: [usize; 3],
    m: Material,
    kind: TemplateKind,
) -> Cnn<T> {
    let grid = Grid::new_box([0.0; 3], h, cubes, m).unwrap();
    Cnn::<T>::new(
        grid,
        CnnParams {
            templates: kind,
            ..CnnParams::default()
        },
    )
    .unwrap()
}

/// The box region of the plane `axis = value` (a thin slab around it).
fn plane(axis: usize, value: f64) -> Region {
    let mut min = [-1e3; 3];
    let mut max = [1e3; 3];
    min[axis] = value - 1e-9;
    max[axis] = value + 1e-9;
    Region::Box { min, max }
}

/// Applies a uniform traction (Pa) to the free faces whose centres lie in
/// `region`; returns the total applied force (N).
fn apply_traction<T: hapticell_core::Real>(
    cnn: &mut Cnn<T>,
    region: &Region,
    t: [f64; 3],
) -> [f64; 3] {
    let (forces, faces) = cnn.traction_forces(region, t);
    assert!(faces > 0, "no face in the traction region");
    let mut total = [0.0; 3];
    for (n, f) in forces {
        cnn.add_force(n, f);
        for a in 0..3 {
            total[a] += f[a];
        }
    }
    total
}

fn tight() -> SolveOptions {
    SolveOptions {
        tolerance: 1e-12,
        ..SolveOptions::default()
    }
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

// ---------------------------------------------------------------------
// 1. Patch test
// ---------------------------------------------------------------------

#[test]
fn patch_test_hex_reproduces_linear_field() {
    // A 5 x 4 x 3 block at h = 0.05 m, liver; every boundary node follows
    // u(x) = G x + c, the interior is free.
    let g = [
        [0.010, -0.004, 0.002],
        [0.003, 0.007, -0.005],
        [-0.006, 0.001, 0.009],
    ];
    let c = [1e-3, -2e-3, 5e-4];
    let exact = |p: [f64; 3]| -> [f64; 3] {
        std::array::from_fn(|a| c[a] + (0..3).map(|b| g[a][b] * p[b]).sum::<f64>())
    };
    let mut cnn = box_cnn::<f64>(0.05, [5, 4, 3], Material::liver(), TemplateKind::Hex);
    let cells: Vec<NodeId> = cnn.cells().collect();
    let mut interior = Vec::new();
    for &n in &cells {
        if cnn.is_surface(n) {
            let u = exact(cnn.position(n));
            cnn.fix(n, Components::ALL, u);
        } else {
            interior.push(n);
        }
    }
    assert_eq!(interior.len(), 4 * 3 * 2);
    let report = cnn.solve_static(&SolveOptions {
        tolerance: 1e-14,
        ..SolveOptions::default()
    });
    assert!(report.converged, "{report:?}");
    let scale = cells
        .iter()
        .map(|&n| norm(exact(cnn.position(n))))
        .fold(0.0, f64::max);
    let mut worst = 0.0f64;
    for &n in &interior {
        let u = cnn.displacement(n);
        let e = exact(cnn.position(n));
        worst = worst.max(norm([u[0] - e[0], u[1] - e[1], u[2] - e[2]]) / scale);
    }
    println!(
        "patch test: {} interior nodes, worst relative error {worst:.2e} ({} CG iterations)",
        interior.len(),
        report.iterations
    );
    assert!(worst < 1e-9, "patch test error {worst:e}");
}

// ---------------------------------------------------------------------
// 2. Independent FEM (no core template or CNN code below)
// ---------------------------------------------------------------------

/// A compressed sparse row matrix.
struct Csr {
    ptr: Vec<usize>,
    col: Vec<usize>,
    val: Vec<f64>,
}

impl Csr {
    fn from_triplets(n: usize, mut t: Vec<(usize, usize, f64)>) -> Self {
        t.sort_by_key(|&(i, j, _)| (i, j));
        let mut ptr = vec![0; n + 1];
        let mut col = Vec::new();
        let mut val: Vec<f64> = Vec::new();
        let mut last = None;
        for (i, j, v) in t {
            if last == Some((i, j)) {
                *val.last_mut().unwrap() += v;
            } else {
                col.push(j);
                val.push(v);
                ptr[i + 1] = col.len();
                last = Some((i, j));
            }
        }
        for i in 0..n {
            ptr[i + 1] = ptr[i + 1].max(ptr[i]);
        }
        Self { ptr, col, val }
    }
    fn mul(&self, x: &[f64], y: &mut [f64]) {
        for (i, yi) in y.iter_mut().enumerate() {
            *yi = (self.ptr[i]..self.ptr[i + 1])
                .map(|k| self.val[k] * x[self.col[k]])
                .sum();
        }
    }
    fn diag(&self, i: usize) -> f64 {
        (self.ptr[i]..self.ptr[i + 1])
            .find(|&k| self.col[k] == i)
            .map(|k| self.val[k])
            .unwrap_or(0.0)
    }
}

/// Element stiffness of a trilinear hexahedron of edge `h` by 2x2x2 Gauss
/// quadrature of `B^T D B` (Voigt notation, engineering shear strains).
/// Local node `a` sits at natural coordinates `(+-1, +-1, +-1)` with bit
/// 0/1/2 of `a` selecting + along x/y/z.
fn hex_element_stiffness(h: f64, lambda: f64, mu: f64) -> Vec<Vec<f64>> {
    let mut d = [[0.0; 6]; 6];
    for i in 0..3 {
        for j in 0..3 {
            d[i][j] = lambda;
        }
        d[i][i] = lambda + 2.0 * mu;
        d[i + 3][i + 3] = mu;
    }
    let gp = 1.0 / 3f64.sqrt();
    let jac = h / 2.0; // dx/dxi
    let det = jac * jac * jac;
    let mut k = vec![vec![0.0; 24]; 24];
    for &xi in &[-gp, gp] {
        for &eta in &[-gp, gp] {
            for &zeta in &[-gp, gp] {
                // dN/dx for the 8 nodes.
                let mut dn = [[0.0; 3]; 8];
                for (a, dna) in dn.iter_mut().enumerate() {
                    let s = [
                        if a & 1 == 1 { 1.0 } else { -1.0 },
                        if a & 2 == 2 { 1.0 } else { -1.0 },
                        if a & 4 == 4 { 1.0 } else { -1.0 },
                    ];
                    let f = [1.0 + s[0] * xi, 1.0 + s[1] * eta, 1.0 + s[2] * zeta];
                    *dna = [
                        s[0] * f[1] * f[2] / 8.0 / jac,
                        f[0] * s[1] * f[2] / 8.0 / jac,
                        f[0] * f[1] * s[2] / 8.0 / jac,
                    ];
                }
                // B: 6 x 24, strains (xx, yy, zz, yz, xz, xy).
                let mut b = [[0.0; 24]; 6];
                for a in 0..8 {
                    let [nx, ny, nz] = dn[a];
                    b[0][3 * a] = nx;
                    b[1][3 * a + 1] = ny;
                    b[2][3 * a + 2] = nz;
                    b[3][3 * a + 1] = nz;
                    b[3][3 * a + 2] = ny;
                    b[4][3 * a] = nz;
                    b[4][3 * a + 2] = nx;
                    b[5][3 * a] = ny;
                    b[5][3 * a + 1] = nx;
                }
                let mut db = [[0.0; 24]; 6];
                for i in 0..6 {
                    for c in 0..24 {
                        db[i][c] = (0..6).map(|q| d[i][q] * b[q][c]).sum();
                    }
                }
                for r in 0..24 {
                    for c in 0..24 {
                        k[r][c] += det * (0..6).map(|q| b[q][r] * db[q][c]).sum::<f64>();
                    }
                }
            }
        }
    }
    k
}

/// Jacobi-preconditioned conjugate gradients on the free dofs; returns the
/// iterations and the final relative residual.
fn fem_cg(k: &Csr, f: &[f64], x: &mut [f64], tol: f64) -> (usize, f64) {
    let n = f.len();
    let dinv: Vec<f64> = (0..n).map(|i| 1.0 / k.diag(i)).collect();
    let mut r = f.to_vec();
    let mut q = vec![0.0; n];
    k.mul(x, &mut q);
    for i in 0..n {
        r[i] -= q[i];
    }
    let bnorm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
    let mut z: Vec<f64> = (0..n).map(|i| dinv[i] * r[i]).collect();
    let mut p = z.clone();
    let mut rz: f64 = (0..n).map(|i| r[i] * z[i]).sum();
    for it in 1..=20 * n {
        k.mul(&p, &mut q);
        let alpha = rz / (0..n).map(|i| p[i] * q[i]).sum::<f64>();
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * q[i];
        }
        let rel = r.iter().map(|v| v * v).sum::<f64>().sqrt() / bnorm;
        if rel < tol {
            return (it, rel);
        }
        for i in 0..n {
            z[i] = dinv[i] * r[i];
        }
        let rz_new: f64 = (0..n).map(|i| r[i] * z[i]).sum();
        for i in 0..n {
            p[i] = z[i] + rz_new / rz * p[i];
        }
        rz = rz_new;
    }
    panic!("FEM CG did not converge");
}

#[test]
fn cnn_matches_independent_fem_on_paper_box() {
    let m = Material::liver(); // Table 1: lambda 5586 Pa, mu 620 Pa
    let (h, cubes) = (0.1, [10usize, 10, 5]);
    let traction_pa = 10.0;
    let nn = [cubes[0] + 1, cubes[1] + 1, cubes[2] + 1];
    let node = |i: usize, j: usize, k: usize| i + nn[0] * (j + nn[1] * k);
    let nodes = nn[0] * nn[1] * nn[2];

    // --- the FEM: global assembly, bottom (z = 0) fixed, top traction.
    let ke = hex_element_stiffness(h, m.lambda_pa, m.mu_pa);
    // Free dof numbering: nodes with k = 0 are fixed.
    let mut dof = vec![usize::MAX; 3 * nodes];
    let mut nfree = 0;
    for k in 1..nn[2] {
        for j in 0..nn[1] {
            for i in 0..nn[0] {
                for a in 0..3 {
                    dof[3 * node(i, j, k) + a] = nfree;
                    nfree += 1;
                }
            }
        }
    }
    let mut trip = Vec::new();
    for k in 0..cubes[2] {
        for j in 0..cubes[1] {
            for i in 0..cubes[0] {
                let gl: Vec<usize> = (0..8)
                    .map(|a| node(i + (a & 1), j + ((a >> 1) & 1), k + (a >> 2)))
                    .collect();
                for r in 0..24 {
                    let gr = dof[3 * gl[r / 3] + r % 3];
                    if gr == usize::MAX {
                        continue;
                    }
                    for c in 0..24 {
                        let gc = dof[3 * gl[c / 3] + c % 3];
                        if gc != usize::MAX {
                            trip.push((gr, gc, ke[r][c]));
                        }
                    }
                }
            }
        }
    }
    let kg = Csr::from_triplets(nfree, trip);
    // Consistent loads of a uniform traction on bilinear faces: h^2/4 per corner.
    let mut f = vec![0.0; nfree];
    for j in 0..cubes[1] {
        for i in 0..cubes[0] {
            for c in 0..4 {
                let n = node(i + (c & 1), j + (c >> 1), cubes[2]);
                f[dof[3 * n + 2]] -= traction_pa * h * h / 4.0;
            }
        }
    }
    let mut x = vec![0.0; nfree];
    let (fem_it, fem_res) = fem_cg(&kg, &f, &mut x, 1e-13);

    // --- the CNN.
    let mut cnn = box_cnn::<f64>(h, cubes, m, TemplateKind::Hex);
    let bottom = plane(2, 0.0);
    let supports = cnn.cells_in(&bottom);
    for &n in &supports {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    let applied = apply_traction(&mut cnn, &plane(2, 0.5), [0.0, 0.0, -traction_pa]);
    // The core's traction loads are the consistent nodal loads above.
    for j in 0..nn[1] {
        for i in 0..nn[0] {
            let fz = cnn.force(cnn.node(i, j, cubes[2]).unwrap())[2];
            let want = f[dof[3 * node(i, j, cubes[2]) + 2]];
            assert!(
                (fz - want).abs() < 1e-12,
                "load at ({i},{j}): {fz} vs {want}"
            );
        }
    }
    let report = cnn.solve_static(&tight());
    assert!(report.converged, "{report:?}");
    assert!(report.iterations > 0 && report.relative_residual <= 1e-12);

    // --- compare at every node, relative to the largest displacement.
    let umax = (0..nfree).map(|i| x[i].abs()).fold(0.0, f64::max);
    let mut worst = 0.0f64;
    for k in 0..nn[2] {
        for j in 0..nn[1] {
            for i in 0..nn[0] {
                let u = cnn.displacement(cnn.node(i, j, k).unwrap());
                for a in 0..3 {
                    let d = dof[3 * node(i, j, k) + a];
                    let fem = if d == usize::MAX { 0.0 } else { x[d] };
                    worst = worst.max((u[a] - fem).abs() / umax);
                }
            }
        }
    }
    // The reported residual is the true one: recompute it with the FEM
    // matrix from the CNN's displacements (u_D = 0, so the reference is
    // ||f||).
    let mut ucnn = vec![0.0; nfree];
    for k in 1..nn[2] {
        for j in 0..nn[1] {
            for i in 0..nn[0] {
                let u = cnn.displacement(cnn.node(i, j, k).unwrap());
                for a in 0..3 {
                    ucnn[dof[3 * node(i, j, k) + a]] = u[a];
                }
            }
        }
    }
    let mut ku = vec![0.0; nfree];
    kg.mul(&ucnn, &mut ku);
    let fnorm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
    let rel_fem = (0..nfree)
        .map(|i| (f[i] - ku[i]).powi(2))
        .sum::<f64>()
        .sqrt()
        / fnorm;
    let ratio = rel_fem / report.relative_residual;
    println!(
        "FEM comparison: CNN-reported relative residual {:.3e}, recomputed with the FEM matrix {rel_fem:.3e}",
        report.relative_residual
    );
    assert!(
        (0.9..1.1).contains(&ratio),
        "reported residual off by {ratio}"
    );
    // Reactions balance the load.
    let r = cnn.total_reaction(&supports);
    let balance = norm([r[0] + applied[0], r[1] + applied[1], r[2] + applied[2]]) / norm(applied);
    println!(
        "FEM comparison: FEM CG {fem_it} it (rel res {fem_res:.1e}), CNN CG {} it (rel res {:.1e}); \
         max |u_cnn - u_fem| / max|u_fem| = {worst:.2e} (max |u| = {umax:.4e} m); \
         reactions {:?} N vs load {:?} N, imbalance {balance:.1e}",
        report.iterations, report.relative_residual, r, applied
    );
    assert!(worst < 1e-6, "CNN vs FEM {worst:e}");
    assert!(balance < 1e-9, "reaction imbalance {balance:e}");
    // Sanity: the total load is 10 Pa over 1 m^2.
    assert!((applied[2] + 10.0).abs() < 1e-12);
}

// ---------------------------------------------------------------------
// 3. Uniaxial bar
// ---------------------------------------------------------------------

/// A 0.1 x 0.1 x 1 bar along z at spacing `h`, the end z = 0 held axially
/// only (`Components::Z` on the face), rigid motion removed at two corner
/// nodes (x, y at the origin; x at (0, 0.1, 0), which stops the rotation
/// about z) without restraining the Poisson contraction, which is zero
/// there in the exact solution.
fn axial_bar<T: hapticell_core::Real>(h: f64, m: Material) -> (Cnn<T>, Vec<NodeId>) {
    let n = (0.1 / h).round() as usize;
    let nl = (1.0 / h).round() as usize;
    let mut cnn = box_cnn::<T>(h, [n, n, nl], m, TemplateKind::Hex);
    let end = cnn.cells_in(&plane(2, 0.0));
    for &c in &end {
        cnn.fix(c, Components::Z, [0.0; 3]);
    }
    let o = cnn.node(0, 0, 0).unwrap();
    cnn.fix(o, Components::X.with(Components::Y), [0.0; 3]);
    let a = cnn.node(0, n, 0).unwrap();
    cnn.fix(a, Components::X, [0.0; 3]);
    (cnn, end)
}

/// Mean z displacement of the loaded end z = 1 (m).
fn end_displacement<T: hapticell_core::Real>(cnn: &Cnn<T>) -> f64 {
    let nodes = cnn.cells_in(&plane(2, 1.0));
    nodes.iter().map(|&n| cnn.displacement(n)[2]).sum::<f64>() / nodes.len() as f64
}

#[test]
fn uniaxial_bar_end_displacement() {
    let m = Material::liver();
    let sigma = 10.0; // Pa, tension
    let exact = sigma * 1.0 / m.young();
    for h in [0.05, 0.025] {
        let (mut cnn, end) = axial_bar::<f64>(h, m);
        let applied = apply_traction(&mut cnn, &plane(2, 1.0), [0.0, 0.0, sigma]);
        let report = cnn.solve_static(&tight());
        assert!(report.converged, "{report:?}");
        let d = end_displacement(&cnn);
        let err = (d - exact).abs() / exact;
        // Poisson contraction is free: lateral strain -nu sigma / E.
        let corner = cnn.displacement(cnn.node((0.1 / h) as usize, 0, 0).unwrap());
        let lateral = corner[0] / 0.1;
        let nu_err =
            (lateral + m.poisson() * sigma / m.young()).abs() / (m.poisson() * sigma / m.young());
        let r = cnn.total_reaction(&end);
        println!(
            "uniaxial bar f64 h = {h}: end displacement {d:.6e} m vs sigma L / E = {exact:.6e} m, \
             rel error {err:.1e}; lateral strain rel error {nu_err:.1e}; reaction z {:.6} N vs load {:.6} N; {} CG it",
            r[2], applied[2], report.iterations
        );
        assert!(err < 0.01, "bar error {err}");
        assert!(
            err < 1e-8,
            "uniform stress is a linear field: hex is exact ({err:e})"
        );
        assert!(nu_err < 1e-6, "Poisson contraction restrained? {nu_err:e}");
        assert!((r[2] + applied[2]).abs() < 1e-9 * applied[2]);
    }
    // The real-time precision.
    let (mut cnn, _) = axial_bar::<f32>(0.025, m);
    apply_traction(&mut cnn, &plane(2, 1.0), [0.0, 0.0, sigma]);
    // f32 CG stalls near a relative residual of 5e-4 on this slender bar
    // (f64 needs 1050 iterations: it is ill-conditioned); the displacement
    // is still far inside the bound.
    let report = cnn.solve_static(&SolveOptions {
        tolerance: 1e-3,
        ..SolveOptions::default()
    });
    assert!(report.converged, "{report:?}");
    let d = end_displacement(&cnn);
    let err = (d - exact).abs() / exact;
    println!(
        "uniaxial bar f32 h = 0.025: rel error {err:.1e} ({} CG it, rel res {:.1e}, converged {})",
        report.iterations, report.relative_residual, report.converged
    );
    assert!(err < 0.01, "f32 bar error {err}");
}

// ---------------------------------------------------------------------
// 6. fd versus hex
// ---------------------------------------------------------------------

/// Static solution of the paper's box (bottom fixed, 10 Pa down on top),
/// sampled at the nodes of the h = 0.1 grid.
fn paper_box_coarse_nodes(h: f64, kind: TemplateKind) -> (Vec<[f64; 3]>, usize) {
    let r = (0.1 / h).round() as usize;
    let cubes = [10 * r, 10 * r, 5 * r];
    let mut cnn = box_cnn::<f64>(h, cubes, Material::liver(), kind);
    for n in cnn.cells_in(&plane(2, 0.0)) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    apply_traction(&mut cnn, &plane(2, 0.5), [0.0, 0.0, -10.0]);
    let report = cnn.solve_static(&SolveOptions {
        tolerance: 1e-10,
        ..SolveOptions::default()
    });
    assert!(report.converged, "{kind:?} h = {h}: {report:?}");
    let mut out = Vec::new();
    for k in 0..=5 {
        for j in 0..=10 {
            for i in 0..=10 {
                out.push(cnn.displacement(cnn.node(i * r, j * r, k * r).unwrap()));
            }
        }
    }
    (out, report.iterations)
}

#[test]
fn fd_converges_to_hex_as_h_halves() {
    let mut errors = Vec::new();
    for h in [0.1, 0.05, 0.025] {
        let (hex, it_hex) = paper_box_coarse_nodes(h, TemplateKind::Hex);
        let (fd, it_fd) = paper_box_coarse_nodes(h, TemplateKind::Fd);
        let umax = hex.iter().map(|&u| norm(u)).fold(0.0, f64::max);
        let diff = hex
            .iter()
            .zip(&fd)
            .map(|(a, b)| norm([a[0] - b[0], a[1] - b[1], a[2] - b[2]]))
            .fold(0.0, f64::max);
        let top_hex = hex[hex.len() - 61][2]; // node (5, 5, 5): top centre
        let top_fd = fd[fd.len() - 61][2];
        let e = diff / umax;
        println!(
            "fd vs hex h = {h}: max |u_fd - u_hex| / max |u_hex| = {e:.3e}; top centre u_z hex {top_hex:.5e} fd {top_fd:.5e} m; CG it hex {it_hex} fd {it_fd}"
        );
        errors.push(e);
    }
    assert!(
        errors[1] < errors[0] && errors[2] < errors[1],
        "fd - hex does not decrease: {errors:?}"
    );
}

// ---------------------------------------------------------------------
// 7. Cantilever
// ---------------------------------------------------------------------

#[test]
fn cantilever_tip_deflection_approaches_timoshenko() {
    let (e, nu) = (1800.0, 0.3);
    let m = Material::from_young_poisson(e, nu, 1000.0, 0.0).unwrap();
    let (l, d) = (1.0, 0.1);
    let p = 1e-3; // N, downward (-z) at the tip
    let i_area = d * d * d * d / 12.0;
    let area = d * d;
    let g = m.mu_pa;
    let kappa = 10.0 * (1.0 + nu) / (12.0 + 11.0 * nu);
    let timoshenko = p * l * l * l / (3.0 * e * i_area) + p * l / (kappa * g * area);
    let mut ratios = Vec::new();
    for h in [0.1, 0.05, 0.025, 0.0125] {
        let n = (d / h).round() as usize;
        let nl = (l / h).round() as usize;
        let mut cnn = box_cnn::<f64>(h, [nl, n, n], m, TemplateKind::Hex);
        let root = cnn.cells_in(&plane(0, 0.0));
        for &c in &root {
            cnn.fix(c, Components::ALL, [0.0; 3]);
        }
        // The tip load as a uniform shear traction on the end face.
        let applied = apply_traction(&mut cnn, &plane(0, l), [0.0, 0.0, -p / area]);
        let report = cnn.solve_static(&SolveOptions {
            tolerance: 1e-10,
            ..SolveOptions::default()
        });
        assert!(report.converged, "h = {h}: {report:?}");
        let tip = cnn.cells_in(&plane(0, l));
        let w = -tip.iter().map(|&c| cnn.displacement(c)[2]).sum::<f64>() / tip.len() as f64;
        let r = cnn.total_reaction(&root);
        assert!(
            (r[2] + applied[2]).abs() < 1e-8 * p,
            "reaction {r:?} vs {applied:?}"
        );
        let ratio = w / timoshenko;
        println!(
            "cantilever h = {h} ({n} cubes through the depth): tip deflection {w:.5e} m, \
             Timoshenko {timoshenko:.5e} m, ratio {ratio:.4}; {} CG it",
            report.iterations
        );
        ratios.push(ratio);
    }
    for w in ratios.windows(2) {
        assert!(
            (w[1] - 1.0).abs() < (w[0] - 1.0).abs(),
            "not a monotone approach: {ratios:?}"
        );
    }
    // Coarse trilinear grids lock (too stiff), the finest is close.
    assert!(ratios[0] < ratios[3]);
    assert!((ratios[3] - 1.0).abs() < 0.05, "finest ratio {}", ratios[3]);
}

// ---------------------------------------------------------------------
// Solver reports, reactions, and the plain CNN relaxation
// ---------------------------------------------------------------------

#[test]
fn jacobi_relaxation_reaches_the_cg_answer() {
    let m = Material::liver();
    let build = || {
        let mut cnn = box_cnn::<f64>(0.01, [6, 6, 3], m, TemplateKind::Hex);
        for n in cnn.cells_in(&plane(2, 0.0)) {
            cnn.fix(n, Components::ALL, [0.0; 3]);
        }
        // A prescribed indentation at the top centre plus a side force.
        let top = cnn.node(3, 3, 3).unwrap();
        cnn.fix(top, Components::Z, [0.0, 0.0, -1e-3]);
        let side = cnn.node(6, 3, 2).unwrap();
        cnn.set_force(side, [-1e-3, 0.0, 0.0]);
        (cnn, top)
    };
    let (mut cg, top) = build();
    let rc = cg.solve_static(&tight());
    let (mut jac, _) = build();
    let rj = jac.solve_static(&SolveOptions {
        tolerance: 1e-10,
        max_iterations: 200_000,
        method: Method::Jacobi,
    });
    assert!(rc.converged && rj.converged, "{rc:?} {rj:?}");
    assert!(rj.relative_residual <= 1e-10 && rj.iterations > rc.iterations);
    let umax = cg.max_displacement_m();
    let diff = cg
        .cells()
        .map(|n| {
            let (a, b) = (cg.displacement(n), jac.displacement(n));
            norm([a[0] - b[0], a[1] - b[1], a[2] - b[2]])
        })
        .fold(0.0, f64::max);
    // The indenter's reaction (the haptic force) agrees too.
    let (fa, fb) = (cg.reaction(top)[2], jac.reaction(top)[2]);
    println!(
        "Jacobi vs CG: {} sweeps vs {} CG it; max |u_J - u_CG| / max |u| = {:.2e}; indenter force {fa:.6e} vs {fb:.6e} N",
        rj.iterations,
        rc.iterations,
        diff / umax
    );
    assert!(diff / umax < 1e-7);
    assert!((fa - fb).abs() < 1e-6 * fa.abs());
    // Every support and the indenter together balance the side force.
    let all_fixed: Vec<NodeId> = cg
        .cells()
        .filter(|&n| cg.fixed(n) != Components::NONE)
        .collect();
    let r = cg.total_reaction(&all_fixed);
    assert!(
        (r[0] - 1e-3).abs() < 1e-9 && r[1].abs() < 1e-9 && r[2].abs() < 1e-9,
        "{r:?}"
    );
}

#[test]
fn split_sweep_matches_full_sweep_and_converges() {
    use hapticell_core::Field3;
    use hapticell_core::kernel::sweep_range;
    let m = Material::liver();
    let mut cnn = box_cnn::<f64>(0.01, [5, 4, 3], m, TemplateKind::Hex);
    for n in cnn.cells_in(&plane(2, 0.0)) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    apply_traction(&mut cnn, &plane(2, 0.03), [0.0, 2.0, -5.0]);
    let mut reference = cnn.clone();
    reference.solve_static(&tight());
    let len = cnn.lattice().len();
    let cells = cnn.lattice().cells.clone();
    let sweep = cnn.static_sweep();
    let (mut u, mut one, mut two) = (Field3::zeros(len), Field3::zeros(len), Field3::zeros(len));
    let mut rr = f64::INFINITY;
    for _ in 0..3000 {
        rr = sweep_range(&sweep, &u, one.slice_mut());
        let mid = cells.len() / 2;
        let (lo, hi) = two.slice_mut().split_at(cells[mid] as usize);
        let r0 = sweep_range(&sweep.with_cells(&cells[..mid]), &u, lo);
        let r1 = sweep_range(&sweep.with_cells(&cells[mid..]), &u, hi);
        assert_eq!(one, two, "two halves differ from one sweep");
        assert!((r0 + r1 - rr).abs() <= 1e-12 * rr);
        std::mem::swap(&mut u, &mut one);
    }
    let diff = reference
        .cells()
        .map(|n| {
            let a = reference.displacement(n);
            let b = u.get(n.index());
            norm([a[0] - b[0], a[1] - b[1], a[2] - b[2]])
        })
        .fold(0.0, f64::max);
    let rel = diff / reference.max_displacement_m();
    println!("sweep kernel: 3000 sweeps, residual^2 {rr:.2e}, rel diff to CG {rel:.2e}");
    assert!(rel < 1e-6, "{rel:e}");
}
