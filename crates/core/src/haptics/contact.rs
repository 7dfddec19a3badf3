//! Contact response: the touched cells are carried to the tool's surface
//! and held there while the tool pushes, and let go when the tissue would
//! pull on the tool.
//!
//! # Holding
//!
//! A cell that the tool touches (eq. 19, [`crate::haptics::collision`]) is
//! **engaged**: its deformed position `q = p + u` is projected radially onto
//! the contact sphere `||x - c|| = r_c`, `r_c = r_t + r_n` (tool radius plus
//! node radius, so the node sphere rests on the tool sphere), and the cell's
//! free displacement components are fixed there ([`Cnn::fix`]). Every tick,
//! before the network is stepped, every held cell is projected again onto
//! the sphere around the tool's new centre: it follows the tool in and out
//! (a rigid, frictionless-in-the-limit sphere: the projection is radial, so a
//! held cell slides over the sphere as the tool moves sideways).
//!
//! Components that the scenario itself fixed (supports, rollers, symmetry
//! planes) are never taken over: the contact holds only the others, and a
//! cell fixed in all three by the scenario is never engaged. Releasing a
//! cell frees only the components the contact held
//! ([`Cnn::release_components`]), so the scenario's supports survive any
//! contact.
//!
//! # The release rule (no sticking)
//!
//! After the step, the reaction at a held cell `R_i` ([`Cnn::reaction`],
//! restricted to the components the contact holds) is the force the tool
//! exerts on the cell. With `n_i = (q_i - c) / ||q_i - c||` the outward
//! normal of the tool at the cell, the contact is compressive while
//! `R_i . n_i > f_release` (`f_release` = [`ContactSet::release_threshold_n`],
//! 0 N by default). A cell with `R_i . n_i <= f_release` would need the tool
//! to pull it: it is released on that tick and contributes nothing to the
//! force. A released cell is free; it is engaged again only if it
//! penetrates the tool again. Hence the tool never pulls the tissue, and the
//! force on the tool always has a non-negative component along each held
//! cell's normal.
//!
//! # Minimum hold (no chatter)
//!
//! Engaging a cell moves it onto the tool within one tick, and when the tool
//! stops, a held cell is stopped within one tick too. After a dynamic step
//! the reaction of such a cell is dominated by its inertia (`M a`, with `a`
//! of the order of the jump over `dt^2`), not by the tissue: on a coarse
//! grid (a 2 cm cell of liver weighs 8 g) a 1 cm tool stopping from 5 cm/s
//! sees `M a = 0.4 N` pulling at a cell the tissue pushes with less. The
//! plain rule then releases the cell, the tissue pushes it back into the
//! tool on the next tick, it is engaged with a new kick, released again:
//! a limit cycle of engage / release every few ticks for as long as the
//! tool holds still, the rendered force switching between 0 and the rate
//! limit each time (seen: a liver dome of 2 cm cells, 5 cm/s press, a
//! 3-tick cycle through the whole hold).
//!
//! So a newly engaged cell is held for at least
//! [`ContactSet::min_hold_ticks`] ticks (default 5). The count comes from
//! the dynamic step (BDF2, [`crate::solver`]): its right-hand side uses
//! `u_n, u_(n-1), v_n, v_(n-1)` and `v` is made from the last three
//! displacements, so a jump of a cell's displacement at one step is out of
//! its reaction only four steps later: the fifth reaction after an
//! engagement is the tissue's. During the first four a reaction that is not
//! compressive does **not** release the cell but is **left out of the
//! force**: the tool still never pulls, and the tissue is held at most
//! 4 ticks longer than the plain rule would (4 ms at 1 kHz). From the fifth
//! on the plain rule applies. The scene sets the hold to 0 in
//! quasi-static mode, where there is no inertia and no kick.
//!
//! # The force
//!
//! The tissue's force on the tool is minus the sum of the reactions of the
//! held cells: elastic, viscous and inertial (`K u + C v + M a - f` after a
//! dynamic step), i.e. the paper's "displacement, velocity and acceleration
//! of the target node and its neighbours".

use crate::cnn::{Cnn, Components, NodeId};
use crate::real::Real;

use super::collision::dist2;

/// One held cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    /// The cell.
    pub node: NodeId,
    /// Its rest position (m).
    pub rest_m: [f64; 3],
    /// The components the contact holds.
    pub comps: Components,
    /// The displacement the contact prescribes for them (m).
    pub target_m: [f64; 3],
    /// Ticks resolved since the cell was engaged (saturating).
    pub age_ticks: u32,
}

/// A held cell's reaction, split along the tool's normal at the cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldReaction {
    /// The force of the tool on the cell, in the components the contact
    /// holds (N; the cell's share of the force on the tool is minus it).
    pub reaction_n: [f64; 3],
    /// The tool's outward normal at the cell, `(q - c) / |q - c|` (unit).
    pub normal: [f64; 3],
    /// The reaction along the normal (N): positive while the tool pushes.
    pub normal_n: f64,
}

impl Held {
    /// The cell's reaction after a step with the tool centre at `c` (m).
    pub fn reaction<T: Real>(&self, cnn: &Cnn<T>, c: [f64; 3]) -> HeldReaction {
        let r = cnn.reaction(self.node);
        let r = std::array::from_fn::<f64, 3, _>(|a| if self.comps.has(a) { r[a] } else { 0.0 });
        let q = add(self.rest_m, cnn.displacement(self.node));
        let len = dist2(q, c).sqrt();
        let n = if len > 0.0 {
            sub(q, c).map(|x| x / len)
        } else {
            outward(self.rest_m, c)
        };
        HeldReaction {
            reaction_n: r,
            normal: n,
            normal_n: r[0] * n[0] + r[1] * n[1] + r[2] * n[2],
        }
    }
}

/// What resolving the contacts after a step gave.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Resolution {
    /// The tissue's force on the tool: minus the sum of the held cells'
    /// reactions (N, scene frame).
    pub force_n: [f64; 3],
    /// Cells still held.
    pub held: usize,
    /// Cells released by the no-sticking rule on this tick.
    pub released: usize,
    /// Cells whose reaction pulled but which were kept by the minimum hold
    /// (and left out of the force) on this tick.
    pub kept: usize,
    /// Largest displacement magnitude of a held cell (m): the indentation.
    pub indentation_m: f64,
}

/// Which components of a touched cell the contact holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HoldMode {
    /// Every component the scenario left free, at the radial projection
    /// onto the tool (no slip within a tick).
    #[default]
    NoSlip,
    /// Only the free component along the axis closest to the tool's normal
    /// at the cell, moved onto the tool's surface along that axis; the other
    /// two stay free, so the cell slides over the tool without friction (up
    /// to the tilt of the normal from that axis, at most 54.7 degrees).
    NormalAxis,
}

/// The components to hold and the held position (m) of a cell at `q`
/// (rest position `rest`) on the contact sphere `(c, r_c)`, holding only
/// components of `free`; `None` if it holds nothing.
fn hold_target(
    mode: HoldMode,
    q: [f64; 3],
    c: [f64; 3],
    r_c: f64,
    rest: [f64; 3],
    free: Components,
) -> Option<(Components, [f64; 3])> {
    if free == Components::NONE {
        return None;
    }
    let radial = project_to_sphere(q, c, r_c, outward(rest, c));
    match mode {
        HoldMode::NoSlip => Some((free, radial)),
        HoldMode::NormalAxis => {
            let n = outward(q, c);
            let axis = (0..3)
                .filter(|&a| free.has(a))
                .max_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs()))?;
            let mut t = q;
            let lateral: f64 = (0..3)
                .filter(|&b| b != axis)
                .map(|b| (q[b] - c[b]) * (q[b] - c[b]))
                .sum();
            let rad = r_c * r_c - lateral;
            t[axis] = if rad > 0.0 {
                c[axis] + n[axis].signum() * rad.sqrt()
            } else {
                radial[axis]
            };
            Some((Components(1 << axis), t))
        }
    }
}

/// Default of [`ContactSet::min_hold_ticks`]: a displacement jump leaves
/// the BDF2 step's history after four steps (module docs).
pub const DEFAULT_MIN_HOLD_TICKS: u32 = 5;

/// The set of held cells, preallocated.
#[derive(Debug, Clone)]
pub struct ContactSet {
    held: Vec<Held>,
    /// Whether each padded lattice node is held.
    is_held: Vec<bool>,
    capacity: usize,
    /// Engagements refused because the set was full (since creation).
    pub overflow: u64,
    /// `f_release` of the release rule (N).
    pub release_threshold_n: f64,
    /// Which components a touched cell is held in.
    pub hold: HoldMode,
    /// Ticks a newly engaged cell is held whatever its reaction (see the
    /// module docs, "Minimum hold"); 0 turns the minimum hold off.
    pub min_hold_ticks: u32,
}

/// The point of the sphere `(c, r)` nearest `q`, radially; `fallback` (a
/// unit vector) is the direction used when `q` is at the centre.
#[inline]
pub fn project_to_sphere(q: [f64; 3], c: [f64; 3], r: f64, fallback: [f64; 3]) -> [f64; 3] {
    let d = [q[0] - c[0], q[1] - c[1], q[2] - c[2]];
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let n = if len > 1e-12 * r.max(1e-300) && len.is_finite() {
        [d[0] / len, d[1] / len, d[2] / len]
    } else {
        fallback
    };
    [c[0] + r * n[0], c[1] + r * n[1], c[2] + r * n[2]]
}

impl ContactSet {
    /// A set holding at most `capacity` cells of a lattice of
    /// `lattice_len` padded nodes.
    pub fn new(capacity: usize, lattice_len: usize) -> Self {
        Self {
            held: Vec::with_capacity(capacity),
            is_held: vec![false; lattice_len],
            capacity,
            overflow: 0,
            release_threshold_n: 0.0,
            hold: HoldMode::NoSlip,
            min_hold_ticks: DEFAULT_MIN_HOLD_TICKS,
        }
    }

    /// The held cells.
    pub fn held(&self) -> &[Held] {
        &self.held
    }

    /// Number of held cells.
    pub fn len(&self) -> usize {
        self.held.len()
    }

    /// Whether no cell is held.
    pub fn is_empty(&self) -> bool {
        self.held.is_empty()
    }

    /// Largest number of cells the set holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Whether `n` is held.
    #[inline]
    pub fn contains(&self, n: NodeId) -> bool {
        self.is_held[n.index()]
    }

    /// Moves every held cell onto the contact sphere `(c, r_c)` (m): the
    /// constraint of the coming step.
    pub fn carry<T: Real>(&mut self, cnn: &mut Cnn<T>, c: [f64; 3], r_c: f64) {
        for h in &mut self.held {
            let u = cnn.displacement(h.node);
            let q = add(h.rest_m, u);
            let free = Components(h.comps.0 | (Components::ALL.0 & !cnn.fixed(h.node).0));
            let Some((comps, target)) = hold_target(self.hold, q, c, r_c, h.rest_m, free) else {
                continue;
            };
            if comps != h.comps {
                cnn.release_components(h.node, h.comps);
                h.comps = comps;
            }
            h.target_m = sub(target, h.rest_m);
            cnn.fix(h.node, h.comps, h.target_m);
        }
    }

    /// Engages cell `n` (rest position `rest_m`, deformed position `q`):
    /// holds its free components on the contact sphere `(c, r_c)`. Returns
    /// false (and counts an overflow) if the set is full, false if the
    /// scenario fixes all its components or it is already held.
    pub fn engage<T: Real>(
        &mut self,
        cnn: &mut Cnn<T>,
        n: NodeId,
        rest_m: [f64; 3],
        q: [f64; 3],
        c: [f64; 3],
        r_c: f64,
    ) -> bool {
        if self.is_held[n.index()] {
            return false;
        }
        let scenario = cnn.fixed(n);
        let free = Components(Components::ALL.0 & !scenario.0);
        let Some((comps, target)) = hold_target(self.hold, q, c, r_c, rest_m, free) else {
            return false;
        };
        if self.held.len() >= self.capacity {
            self.overflow += 1;
            return false;
        }
        let target_m = sub(target, rest_m);
        cnn.fix(n, comps, target_m);
        self.is_held[n.index()] = true;
        self.held.push(Held {
            node: n,
            rest_m,
            comps,
            target_m,
            age_ticks: 0,
        });
        true
    }

    /// After a step: applies the release rule and sums the force on the
    /// tool (see the module docs). `c` is the tool centre of the step (m).
    pub fn resolve<T: Real>(&mut self, cnn: &mut Cnn<T>, c: [f64; 3]) -> Resolution {
        let mut out = Resolution::default();
        let mut i = 0;
        while i < self.held.len() {
            let h = self.held[i];
            let HeldReaction {
                reaction_n: r,
                normal_n: normal,
                ..
            } = h.reaction(cnn, c);
            let u = cnn.displacement(h.node);
            let age = h.age_ticks;
            self.held[i].age_ticks = age.saturating_add(1);
            // NaN reactions are kept (not released) so that the fault shows
            // in the force and the scene zeroes it.
            if normal <= self.release_threshold_n {
                if age + 1 < self.min_hold_ticks {
                    // Minimum hold: kept, and left out of the force.
                    out.kept += 1;
                    i += 1;
                    continue;
                }
                cnn.release_components(h.node, h.comps);
                self.is_held[h.node.index()] = false;
                self.held.swap_remove(i);
                out.released += 1;
                continue;
            }
            // Blend-in: during the minimum hold a cell's reaction is the
            // kick of its engagement as much as the tissue's, so it enters
            // the force in equal steps over the hold instead of at once.
            let w = if age + 1 < self.min_hold_ticks {
                f64::from(age + 1) / f64::from(self.min_hold_ticks)
            } else {
                1.0
            };
            for (f, ra) in out.force_n.iter_mut().zip(r) {
                *f -= w * ra;
            }
            let um = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
            if um > out.indentation_m || um.is_nan() {
                out.indentation_m = um;
            }
            i += 1;
        }
        out.held = self.held.len();
        out
    }

    /// Moves the held cells' displacements to their prescribed values at
    /// once (what the next step would do), without a step: a kinematic
    /// update for [`crate::haptics::HapticScene::tick_without_physics`].
    pub fn apply_targets<T: Real>(&self, cnn: &mut Cnn<T>) {
        for h in &self.held {
            let mut u = cnn.displacement(h.node);
            for (a, ua) in u.iter_mut().enumerate() {
                if h.comps.has(a) {
                    *ua = h.target_m[a];
                }
            }
            cnn.set_displacement(h.node, u);
        }
    }

    /// Releases every held cell (their scenario constraints stay).
    pub fn release_all<T: Real>(&mut self, cnn: &mut Cnn<T>) {
        for h in &self.held {
            cnn.release_components(h.node, h.comps);
            self.is_held[h.node.index()] = false;
        }
        self.held.clear();
    }
}

#[inline]
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Unit vector from `c` to `p`, or +z if they coincide.
#[inline]
fn outward(p: [f64; 3], c: [f64; 3]) -> [f64; 3] {
    let d = sub(p, c);
    let len = dist2(p, c).sqrt();
    if len > 0.0 && len.is_finite() {
        d.map(|x| x / len)
    } else {
        [0.0, 0.0, 1.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection() {
        let p = project_to_sphere([0.0, 0.0, 0.5], [0.0; 3], 2.0, [1.0, 0.0, 0.0]);
        assert_eq!(p, [0.0, 0.0, 2.0]);
        let p = project_to_sphere([0.0; 3], [0.0; 3], 2.0, [1.0, 0.0, 0.0]);
        assert_eq!(p, [2.0, 0.0, 0.0]);
    }
}
