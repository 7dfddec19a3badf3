//! Triangle meshes the 3D view draws: the lit vertex format, spheres,
//! arrows, smooth normals and the displacement colour map.

use glam::Vec3;

/// One vertex of the lit pipeline: position (m), normal, colour (RGBA,
/// 0..1, gamma space as egui's).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Vertex {
    /// Position (m).
    pub pos: [f32; 3],
    /// Unit normal.
    pub normal: [f32; 3],
    /// Colour.
    pub color: [f32; 4],
}

/// An indexed triangle list in the lit vertex format.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MeshData {
    /// Vertices.
    pub vertices: Vec<Vertex>,
    /// Triangle corner indices, three per triangle.
    pub indices: Vec<u32>,
}

impl MeshData {
    /// Empties the mesh, keeping its allocations.
    pub fn clear(&mut self) {
        self.vertices.clear();
        self.indices.clear();
    }

    /// Appends `other` with its indices shifted.
    pub fn append(&mut self, other: &MeshData) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.indices.extend(other.indices.iter().map(|i| i + base));
    }

    /// Appends a copy of the unit mesh `unit` scaled by `scale`, moved to
    /// `center` and painted `color`.
    pub fn append_instance(&mut self, unit: &MeshData, center: Vec3, scale: f32, color: [f32; 4]) {
        let base = self.vertices.len() as u32;
        self.vertices.extend(unit.vertices.iter().map(|v| Vertex {
            pos: (Vec3::from(v.pos) * scale + center).into(),
            normal: v.normal,
            color,
        }));
        self.indices.extend(unit.indices.iter().map(|i| i + base));
    }
}

/// A unit sphere (radius 1 at the origin): an icosahedron subdivided
/// `levels` times (0: 12 vertices; 2: 162).
pub fn unit_sphere(levels: u32) -> MeshData {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut pos: Vec<Vec3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Vec3::from(*p).normalize())
    .collect();
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid = std::collections::HashMap::new();
        let mut midpoint = |a: u32, b: u32, pos: &mut Vec<Vec3>| -> u32 {
            let key = (a.min(b), a.max(b));
            *mid.entry(key).or_insert_with(|| {
                pos.push(((pos[a as usize] + pos[b as usize]) * 0.5).normalize());
                pos.len() as u32 - 1
            })
        };
        let mut next = Vec::with_capacity(tris.len() * 4);
        for [a, b, c] in tris {
            let ab = midpoint(a, b, &mut pos);
            let bc = midpoint(b, c, &mut pos);
            let ca = midpoint(c, a, &mut pos);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        tris = next;
    }
    MeshData {
        vertices: pos
            .iter()
            .map(|p| Vertex {
                pos: (*p).into(),
                normal: (*p).into(),
                color: [1.0; 4],
            })
            .collect(),
        indices: tris.into_iter().flatten().collect(),
    }
}

/// An arrow from `from` to `to` (m): a shaft of radius `radius` and a cone
/// head three radii wide; nothing if the arrow is shorter than 1 um.
pub fn append_arrow(mesh: &mut MeshData, from: Vec3, to: Vec3, radius: f32, color: [f32; 4]) {
    let axis = to - from;
    let len = axis.length();
    if len < 1e-6 {
        return;
    }
    let w = axis / len;
    let u = w.any_orthonormal_vector();
    let v = w.cross(u);
    let head = (radius * 6.0).min(len * 0.5);
    let shaft_end = to - w * head;
    const SIDES: u32 = 16;
    let ring = |i: u32| {
        let a = i as f32 / SIDES as f32 * std::f32::consts::TAU;
        u * a.cos() + v * a.sin()
    };
    let push = |mesh: &mut MeshData, p: Vec3, n: Vec3| {
        mesh.vertices.push(Vertex {
            pos: p.into(),
            normal: n.into(),
            color,
        });
        mesh.vertices.len() as u32 - 1
    };
    // Shaft.
    let base = mesh.vertices.len() as u32;
    for i in 0..SIDES {
        let r = ring(i);
        push(mesh, from + r * radius, r);
        push(mesh, shaft_end + r * radius, r);
    }
    for i in 0..SIDES {
        let j = (i + 1) % SIDES;
        let (a, b, c, d) = (
            base + 2 * i,
            base + 2 * i + 1,
            base + 2 * j,
            base + 2 * j + 1,
        );
        mesh.indices.extend([a, c, b, b, c, d]);
    }
    // Head: a cone with a flat back.
    let tip = push(mesh, to, w);
    let back = push(mesh, shaft_end, -w);
    let base = mesh.vertices.len() as u32;
    let slope = head / (radius * 3.0);
    for i in 0..SIDES {
        let r = ring(i);
        let n = (r * slope + w).normalize();
        push(mesh, shaft_end + r * radius * 3.0, n);
        push(mesh, shaft_end + r * radius * 3.0, -w);
    }
    for i in 0..SIDES {
        let j = (i + 1) % SIDES;
        mesh.indices.extend([
            base + 2 * i,
            base + 2 * j,
            tip,
            base + 2 * j + 1,
            base + 2 * i + 1,
            back,
        ]);
    }
}

/// Area-weighted smooth vertex normals of a triangle list.
pub fn smooth_normals(positions: &[Vec3], indices: &[u32], out: &mut Vec<Vec3>) {
    out.clear();
    out.resize(positions.len(), Vec3::ZERO);
    for t in indices.chunks_exact(3) {
        let (a, b, c) = (t[0] as usize, t[1] as usize, t[2] as usize);
        let n = (positions[b] - positions[a]).cross(positions[c] - positions[a]);
        out[a] += n;
        out[b] += n;
        out[c] += n;
    }
    for n in out.iter_mut() {
        *n = n.try_normalize().unwrap_or(Vec3::Z);
    }
}

/// The colour of a displacement magnitude `s` in 0..1 (clamped): a
/// perceptually ordered blue-cyan-green-yellow-red ramp (after "turbo").
pub fn colormap(s: f32) -> [f32; 4] {
    const STOPS: [[f32; 3]; 6] = [
        [0.19, 0.07, 0.23],
        [0.16, 0.47, 0.92],
        [0.10, 0.83, 0.71],
        [0.64, 0.99, 0.24],
        [0.98, 0.73, 0.22],
        [0.80, 0.12, 0.03],
    ];
    let s = if s.is_finite() {
        s.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = s * (STOPS.len() - 1) as f32;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f32;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    [
        a[0] + (b[0] - a[0]) * f,
        a[1] + (b[1] - a[1]) * f,
        a[2] + (b[2] - a[2]) * f,
        1.0,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_is_closed_and_unit() {
        let s = unit_sphere(2);
        assert_eq!(s.vertices.len(), 162);
        assert_eq!(s.indices.len(), 320 * 3);
        for v in &s.vertices {
            assert!((Vec3::from(v.pos).length() - 1.0).abs() < 1e-5);
        }
        // Outward winding: every face normal points away from the centre.
        let p: Vec<Vec3> = s.vertices.iter().map(|v| Vec3::from(v.pos)).collect();
        for t in s.indices.chunks_exact(3) {
            let (a, b, c) = (p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]);
            assert!((b - a).cross(c - a).dot(a + b + c) > 0.0);
        }
    }

    #[test]
    fn normals_of_a_flat_square_point_up() {
        let p = [Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y];
        let mut n = Vec::new();
        smooth_normals(&p, &[0, 1, 2, 0, 2, 3], &mut n);
        for v in n {
            assert!((v - Vec3::Z).length() < 1e-6);
        }
    }

    #[test]
    fn colormap_runs_cold_to_hot() {
        let lo = colormap(0.0);
        let hi = colormap(1.0);
        assert!(lo[2] > lo[0] && hi[0] > hi[2]);
        assert_eq!(colormap(f32::NAN), colormap(0.0));
        assert_eq!(colormap(7.0), hi);
    }

    #[test]
    fn arrow_has_geometry_only_when_long_enough() {
        let mut m = MeshData::default();
        append_arrow(
            &mut m,
            Vec3::ZERO,
            Vec3::new(0.0, 0.0, 1e-9),
            0.01,
            [1.0; 4],
        );
        assert!(m.vertices.is_empty());
        append_arrow(&mut m, Vec3::ZERO, Vec3::Z, 0.01, [1.0; 4]);
        assert!(m.indices.len() > 100);
        assert!(m.indices.iter().all(|&i| (i as usize) < m.vertices.len()));
    }
}
