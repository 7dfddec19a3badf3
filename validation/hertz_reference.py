#!/usr/bin/env python3
"""Reference for the Hertz indentation test (crates/core/tests/haptics_hertz.rs).

An independent finite-element computation of the same problem as the grid
model's test, axisymmetric: a rigid sphere of radius R pressed to depth d into
a linear-elastic cylinder of radius W and thickness T, lateral face free,
bottom on rollers (u_z = 0, u_r free), small strain, the exact spherical
profile (not Hertz's paraboloid). Quadratic quadrilaterals (scikit-fem),
graded towards the contact; the contact is solved by an active set on the top
surface's nodes:

* frictionless (``--mode frictionless``): a node in contact has u_z on the
  sphere, u_r free; nodes that would need a tensile reaction are released and
  nodes that penetrate are engaged, until the set repeats;
* full stick (``--mode stick``): the depth is applied in small increments, a
  node that touches keeps the radial displacement it had when it touched
  (no slip on the rigid sphere: Spence's 1968 adhesive-contact problem).

The grid's block is a square 6R x 6R x 3R (a quarter 3R x 3R x 3R in the
test); this script uses cylinders: the one inscribed in the square (W = 3R)
and the one circumscribed about it (W = 4.24R) bracket the square (a larger
body held the same way is stiffer), the one of the square's area (W = 3.39R)
is an estimate inside the bracket. The same for the block twice as large
(12R x 12R x 6R: W = 6R, 6.77R, 8.49R, T = 6R).

``--radial`` also runs the grid's default hold (HoldMode::NoSlip) in the
continuum: held nodes re-projected radially onto the sphere around the new
centre at each depth increment, both components prescribed; it depends on
the increment (see docs/validation.md).

Requires numpy, scipy and scikit-fem (pip install scikit-fem). Prints a table
of F / F_Hertz - 1 with F_Hertz = 4/3 E* sqrt(R) d^(3/2), E* = E / (1 - nu^2).

    python3 validation/hertz_reference.py            # the tables in docs/validation.md
    python3 validation/hertz_reference.py --check    # + mesh convergence and the half-space check
"""

import argparse
import math
import sys

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import skfem as fem

E = 1800.0
NU = 0.45


def graded(fine_end, fine_h, total, growth=1.25):
    """Points 0..total: spacing fine_h up to fine_end, then growing."""
    pts = list(np.arange(0.0, fine_end + 0.5 * fine_h, fine_h))
    h = fine_h
    while pts[-1] < total - 1e-12:
        h *= growth
        nxt = pts[-1] + h
        if nxt > total or total - nxt < 0.5 * h:
            nxt = total
        pts.append(nxt)
    return np.array(pts)


class Model:
    """The cylinder r in [0, W], z in [0, T] (the top at z = T), lengths in R."""

    def __init__(self, w, t, fine_h, radius=1.0):
        self.R = radius
        self.T = t
        r = graded(0.8 * radius, fine_h, w)
        # Fine from the top down to 0.8 R, graded below.
        zdown = graded(0.8 * radius, fine_h, t)
        z = np.sort(t - zdown)
        mesh = fem.MeshQuad.init_tensor(r, z)
        self.basis = fem.Basis(mesh, fem.ElementVector(fem.ElementQuad2()), intorder=4)
        lam = E * NU / ((1 + NU) * (1 - 2 * NU))
        mu = E / (2 * (1 + NU))

        @fem.BilinearForm
        def axisym(u, v, w_):
            rr = w_.x[0]

            def strains(f):
                err = f.grad[0][0]
                ezz = f.grad[1][1]
                ett = f.value[0] / rr
                grz = f.grad[0][1] + f.grad[1][0]
                return err, ezz, ett, grz

            a = strains(u)
            b = strains(v)
            tra = a[0] + a[1] + a[2]
            trb = b[0] + b[1] + b[2]
            return 2 * math.pi * rr * (
                lam * tra * trb + 2 * mu * (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) + mu * a[3] * b[3]
            )

        self.K = axisym.assemble(self.basis).tocsr()
        locs = self.basis.doflocs
        self.locs = locs
        bnd = self.basis.get_dofs
        self.axis_r = bnd(lambda x: np.isclose(x[0], 0.0)).all("u^1")
        self.bottom_z = bnd(lambda x: np.isclose(x[1], 0.0)).all("u^2")
        top = bnd(lambda x: np.isclose(x[1], t))
        self.top_z = top.all("u^2")
        self.top_r = top.all("u^1")
        # Pair each top z-dof with the r-dof at the same location.
        key = {tuple(np.round(locs[:, d], 12)): d for d in self.top_r}
        self.top_r_of_z = np.array([key[tuple(np.round(locs[:, d], 12))] for d in self.top_z])
        self.ndof = self.K.shape[0]

    def solve(self, fixed, values):
        """u with u[fixed] = values, K u = 0 elsewhere; and the reactions K u."""
        u = np.zeros(self.ndof)
        u[fixed] = values
        free = np.setdiff1d(np.arange(self.ndof), fixed)
        kff = self.K[free][:, free]
        rhs = -self.K[free][:, fixed] @ values
        u[free] = spla.spsolve(kff.tocsc(), rhs)
        return u, self.K @ u

    def gap_disp(self, d, r):
        """The u_z that puts a top point at radius r on the sphere (m)."""
        rr = np.minimum(np.abs(r), self.R)
        return -(d - (self.R - np.sqrt(self.R**2 - rr**2)))

    def indent(self, d, stick_from=None, deformed_r=True, guess=None):
        """Force (N, for E in Pa and lengths in m) at depth d; the active set
        iterated. stick_from: dict z-dof -> frozen u_r (stick mode)."""
        rz = self.locs[0, self.top_z]
        # Initial guess: Hertz's contact radius sqrt(R d).
        active = rz < math.sqrt(self.R * d) if guess is None else guess.copy()
        ur_top = np.zeros(len(self.top_z))
        seen = set()
        for _ in range(200):
            target = self.gap_disp(d, rz + (ur_top if deformed_r else 0.0))
            fixed = [self.axis_r, self.bottom_z, self.top_z[active]]
            vals = [np.zeros(len(self.axis_r)), np.zeros(len(self.bottom_z)), target[active]]
            if stick_from is not None:
                axis = set(self.axis_r.tolist())
                stuck = [i for i in np.nonzero(active)[0] if self.top_z[i] in stick_from]
                sdofs = [self.top_r_of_z[i] for i in stuck if self.top_r_of_z[i] not in axis]
                svals = [stick_from[self.top_z[i]] for i in stuck if self.top_r_of_z[i] not in axis]
                if sdofs:
                    fixed.append(np.array(sdofs))
                    vals.append(np.array(svals))
            fixed = np.concatenate(fixed)
            vals = np.concatenate(vals)
            fixed, idx = np.unique(fixed, return_index=True)
            vals = vals[idx]
            u, react = self.solve(fixed, vals)
            ur_top = u[self.top_r_of_z]
            uz = u[self.top_z]
            reaction = react[self.top_z]
            new = active.copy()
            # Release: a held node whose reaction pulls (the tool pushes down: reaction < 0).
            new[active & (reaction >= 0.0)] = False
            # Engage: a free node that penetrates.
            tgt = self.gap_disp(d, rz + (ur_top if deformed_r else 0.0))
            new[(~active) & (uz > tgt + 1e-15)] = True
            # Stop when the set repeats and the targets (which move with u_r
            # when the sphere is met at the deformed radius) have settled.
            moved = np.abs(tgt - target)[active].max(initial=0.0)
            settled = moved <= 1e-6 * d
            state = new.tobytes()
            if (np.array_equal(new, active) and settled) or (state in seen and settled):
                active = new
                break
            seen.add(active.tobytes())
            active = new
        force = -react[self.top_z][active].sum()
        contact_r = rz[active].max() if active.any() else 0.0
        self.last_active = active
        return force, contact_r, u


def hertz(d, radius=1.0):
    es = E / (1 - NU**2)
    return 4.0 / 3.0 * es * math.sqrt(radius) * d**1.5


def sneddon(d, radius=1.0):
    """Linear elasticity, rigid sphere, half-space, exact profile (Sneddon 1965)."""
    es = E / (1 - NU**2)
    lo, hi = 1e-9, radius * (1 - 1e-12)
    for _ in range(200):
        a = 0.5 * (lo + hi)
        da = 0.5 * a * math.log((radius + a) / (radius - a))
        lo, hi = (a, hi) if da < d else (lo, a)
    return 0.5 * es * ((a * a + radius * radius) * math.log((radius + a) / (radius - a)) - 2 * a * radius)


def frictionless_table(w, t, fine_h, ratios, deformed_r=True):
    m = Model(w, t, fine_h)
    rows = []
    for q in ratios:
        f, a, _ = m.indent(q, deformed_r=deformed_r)
        rows.append((q, f, a))
    return rows, m.ndof


def stick_table(w, t, fine_h, ratios, steps_per_r=40):
    m = Model(w, t, fine_h)
    frozen = {}
    rows = []
    rz = m.locs[0, m.top_z]
    n = int(round(max(ratios) * steps_per_r))
    for k in range(1, n + 1):
        d = k / steps_per_r
        f, a, u = m.indent(d, stick_from=frozen, guess=getattr(m, "last_active", None))
        # Nodes in contact now and not yet stuck: freeze their u_r.
        tgt = m.gap_disp(d, rz + u[m.top_r_of_z])
        touching = u[m.top_z] <= tgt + 1e-12 * d
        for i in np.nonzero(touching)[0]:
            dz = m.top_z[i]
            if dz not in frozen:
                frozen[dz] = u[m.top_r_of_z[i]]
        if any(abs(k - q * steps_per_r) < 1e-9 for q in ratios):
            rows.append((d, f, a))
    return rows


def radial_table(w, t, fine_h, ratios, increments_per_r):
    """The grid's default hold (HoldMode::NoSlip) in the continuum: depth in
    increments of R / increments_per_r; at each depth, passes of: held nodes
    moved radially onto the sphere around the new centre (both components
    prescribed), penetrating free nodes engaged the same way, solve, nodes
    whose reaction along the sphere's normal is not compressive released;
    until a pass engages and releases nothing or repeats (30 at most)."""
    m = Model(w, t, fine_h)
    rz = m.locs[0, m.top_z]
    rdof = m.top_r_of_z
    zdof = m.top_z
    held = np.zeros(len(zdof), dtype=bool)
    u = np.zeros(m.ndof)
    axis = set(m.axis_r.tolist())
    rows = []
    n = int(round(max(ratios) * increments_per_r))
    for k in range(1, n + 1):
        d = k / increments_per_r
        cz = t + m.R - d
        forces, areas = {}, {}
        cycle = False
        for _ in range(30):
            qr = rz + u[rdof]
            qz = t + u[zdof]
            dr, dz = qr, qz - cz
            ln = np.hypot(dr, dz)
            engage = (~held) & (ln < m.R)
            held = held | engage
            # Radial projection onto the sphere (held and newly engaged).
            pr = m.R * dr / ln
            pz = cz + m.R * dz / ln
            tr, tz = pr - rz, pz - t
            idx = np.nonzero(held)[0]
            fixed = [m.axis_r, m.bottom_z, zdof[idx]]
            vals = [np.zeros(len(m.axis_r)), np.zeros(len(m.bottom_z)), tz[idx]]
            ri = [i for i in idx if rdof[i] not in axis]
            fixed.append(rdof[ri])
            vals.append(tr[ri])
            fixed = np.concatenate(fixed)
            vals = np.concatenate(vals)
            fixed, j = np.unique(fixed, return_index=True)
            u, react = m.solve(fixed, vals[j])
            # The force of this solve: the reactions of the nodes it held.
            solved = -react[zdof][held].sum()
            solved_a = rz[held].max() if held.any() else 0.0
            qr = rz + u[rdof]
            qz = t + u[zdof]
            nr, nz = qr, qz - cz
            ln = np.hypot(nr, nz)
            normal = (react[rdof] * nr + react[zdof] * nz) / ln
            release = held & (normal <= 0.0)
            before = held.tobytes()
            held = held & ~release
            if not engage.any() and not release.any():
                forces[before] = solved
                cycle = False
                break
            if before in forces:
                # The set repeats itself (nodes at the rim that penetrate
                # when free and pull when held): report the cycle's range.
                cycle = True
                break
            forces[before] = solved
            areas[before] = solved_a
        if any(abs(k - q * increments_per_r) < 1e-9 for q in ratios):
            lo, hi = (min(forces.values()), max(forces.values())) if cycle else (solved, solved)
            rows.append((d, lo, hi, solved_a, cycle))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="mesh convergence and the half-space check")
    ap.add_argument("--stick", action="store_true", help="also the full-stick (no-slip) contact")
    ap.add_argument("--radial", action="store_true", help="also the grid's NoSlip hold (radial re-projection)")
    ap.add_argument("--fine", type=float, default=1 / 40, help="element size at the contact (R)")
    args = ap.parse_args()
    ratios = [0.1, 0.2, 0.3]
    print(f"E = {E} Pa, nu = {NU}; lengths in R; F / F_Hertz - 1 (Sneddon: the exact sphere on a half-space)")
    print("sneddon/hertz - 1: " + ", ".join(f"d/R={q}: {100 * (sneddon(q) / hertz(q) - 1):+.2f}%" for q in ratios))
    cases = [
        ("the test's block, inscribed: W = 3R, T = 3R", 3.0, 3.0),
        ("the test's block, same area: W = 3.39R, T = 3R", 3.0 * math.sqrt(4 / math.pi), 3.0),
        ("the test's block, circumscribed: W = 4.24R, T = 3R", 3.0 * math.sqrt(2), 3.0),
        ("wider: W = 6R, T = 3R", 6.0, 3.0),
        ("the larger block, inscribed: W = 6R, T = 6R", 6.0, 6.0),
        ("the larger block, same area: W = 6.77R, T = 6R", 6.0 * math.sqrt(4 / math.pi), 6.0),
        ("the larger block, circumscribed: W = 8.49R, T = 6R", 6.0 * math.sqrt(2), 6.0),
        ("near half-space: W = 40R, T = 40R", 40.0, 40.0),
    ]
    # The sphere met at the deformed radius r + u_r, as the grid model does
    # (it projects deformed positions); and at the rest radius r, as the
    # classical linear theory (Hertz, Sneddon) does.
    for deformed in (True, False):
        for name, w, t in cases if deformed else [cases[0], cases[-1]]:
            rows, ndof = frictionless_table(w, t, args.fine, ratios, deformed)
            where = "deformed" if deformed else "rest"
            print(f"frictionless, sphere met at the {where} radius, {name} ({ndof} dofs, element {args.fine:.4f} R):")
            for q, f, a in rows:
                print(f"  d/R = {q:.2f}: F/F_Hertz - 1 = {100 * (f / hertz(q) - 1):+.2f}%  "
                      f"(F/F_Sneddon - 1 = {100 * (f / sneddon(q) - 1):+.2f}%)  contact radius {a:.3f} R")
            sys.stdout.flush()
    if args.check:
        for fine in (1 / 20, 1 / 40, 1 / 80):
            rows, ndof = frictionless_table(3.0, 3.0, fine, ratios)
            print(f"mesh check W = T = 3R, deformed radius, element {fine:.4f} R ({ndof} dofs): "
                  + ", ".join(f"{100 * (f / hertz(q) - 1):+.2f}%" for q, f, _ in rows))
            sys.stdout.flush()
    if args.radial:
        for inc in (10, 20, 40, 80):
            rows = radial_table(3.0, 3.0, max(args.fine, 1 / 20), ratios, inc)
            print(f"radial re-projection (HoldMode::NoSlip), W = T = 3R, increments R/{inc}: "
                  + ", ".join(f"d/R={q:.1f}: {100 * (lo / hertz(q) - 1):+.2f}%"
                              + (f" to {100 * (hi / hertz(q) - 1):+.2f}% (set cycles)" if cyc else "")
                              for q, lo, hi, _, cyc in rows))
            sys.stdout.flush()
    if args.stick:
        for name, w, t in cases[:1]:
            rows = stick_table(w, t, max(args.fine, 1 / 20), ratios)
            print(f"full stick, {name}:")
            for q, f, a in rows:
                print(f"  d/R = {q:.2f}: F/F_Hertz - 1 = {100 * (f / hertz(q) - 1):+.2f}%  contact radius {a:.3f} R")


if __name__ == "__main__":
    main()
