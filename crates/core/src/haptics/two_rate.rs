//! Two rates: the network stepped at the physics' own period, the force
//! rendered every haptic tick from a **contact model**.
//!
//! A full implicit step of a large organ does not fit a 1 ms haptic tick.
//! So the network is stepped by a physics loop at its own period `T`
//! ([`PhysicsSide::step`]: collide, step, react, as in
//! [`HapticScene::tick`], with the time step `T`), and after each step it
//! hands the haptic side a small [`ContactModel`]: everything needed to
//! compute the tissue's force for any tool position near the one the step
//! used, until the next model arrives. The haptic side
//! ([`ForceRenderer::tick`]) evaluates the latest model at the live tool
//! position every tick and runs the force pipeline; its cost does not
//! depend on the model's size.
//!
//! # The contact model
//!
//! With the tool centre `c_k` the step used and `F_k` the tissue's force
//! on the tool after it, the model is the local linear response
//!
//! ```text
//! F(c, v) = F_k - S (c - c_k + tau (v - v_k))     (cells held)
//! ```
//!
//! where `S` (3 x 3, symmetric, positive semi-definite, N/m) is the contact
//! stiffness as the tool sees it, `v` the tool's velocity (its
//! displacement over the last [`VELOCITY_WINDOW_S`]), `v_k` that same
//! velocity at the tick whose tool sample the step took ([`ToolSample`]),
//! so that the window's lag cancels in `v - v_k` under a steady
//! acceleration and a late step
//! (whose tool moved over more than its time step) does not make a
//! damping force of its own, and `tau` the tissue's retardation time: its
//! viscous templates are the elastic ones scaled by `tau`
//! (`crate::material`), so its quasi-static force is a function of `c +
//! tau v` and the contact's damping is `tau S`, which only dissipates. The
//! secant below is taken over that coordinate too, `g_k = c_k + tau w_k`
//! with `w_k` the tool's velocity by the step's own BDF2 formula (the
//! velocity the held cells had in the step, so the viscous force in
//! `F_k` is `tau S w_k`), so it measures the stiffness alone also while
//! the tool speeds up, stops or turns. The tissue is linear (up to the output
//! saturation), so for a fixed contact set the response is exactly linear
//! in the tool's displacement; what the model must capture is the rate at
//! which the force changes while the tool moves, which for Kelvin-Voigt
//! tissue under a steady motion is the elastic contact stiffness (the
//! viscous force `C v` is already in `F_k`) plus the stiffening from cells
//! engaged as the tool goes deeper. `S` is therefore identified from the
//! physics steps themselves, in the frame of the force:
//!
//! ```text
//! S = k_n n n^T + k_t (I - n n^T),     n = F_k / |F_k|
//! ```
//!
//! a normal and a tangential stiffness. After each step with a tool
//! motion `s = g_k - g_(k-1)` and a force change `y = -(F_k - F_(k-1))`, split into their
//! parts along `n` (`s_n`, `y_n`) and across it (`s_t`, `y_t`), `k_n`
//! moves towards the secant `y_n / s_n` with the weight `s_n^2 / (s_n^2 +
//! s_0^2)` and `k_t` towards `(y_t . s_t) / |s_t|^2` with the weight
//! `|s_t|^2 / (|s_t|^2 + s_0^2)` (`s_0` = [`SECANT_SCALE_CELLS`] grid
//! spacings: a tool at rest teaches nothing). A full 3 x 3 secant would
//! also take a sideways change of the force that the tool's motion does
//! not explain (a cell released on one side) for a coupling, and turn the
//! force sideways as the tool presses on. Both are clamped to
//! `[0, k_max]`, `k_max` the smaller of the device's largest stiffness
//! and `N k_cell` for `N` held cells (`k_cell` below: a contact of many
//! cells is softer than the sum of their punch stiffnesses) and [`HERTZ_MARGIN`] `|F_k| / d` for the
//! indentation `d` (a Hertzian contact has `dF/dd = 3 F / 2 d`), so the
//! model never pushes the hand away harder than a renderable spring or
//! than the contact's own force explains, and never pulls it in. The last
//! bound also keeps the errors of a solve that stopped short of its
//! tolerance out of the stiffness. A force `F(c)` whose direction
//! turns against `F_k` is zero: the tool has left the tissue.
//!
//! # Unloading
//!
//! A contact that unloads sheds cells and softens as its force falls (a
//! Hertzian contact's stiffness `3 F / 2 d` falls with its force), so a
//! straight line extrapolated over a period of a fast release overshoots
//! to zero force well before the tissue lets go, and the next model brings
//! the force back: a buzz at the physics' rate. Where the linear model
//! lowers the force along `n` by `D > 0`, the drop rendered follows a
//! curve with the same slope at the step's tool position ([`Unloading`]).
//! At periods up to [`SHORT_PERIOD_MAX_S`] it is a Hertzian contact's,
//! `|F_k| (1 - (1 - 2 D / 3 |F_k|)^(3/2))`: a stiffness that falls as
//! `F^(1/3)`, zero force where the indentation the slope implies is gone.
//! At longer periods it is `|F_k| (1 - exp(-D / |F_k|))`, a stiffness that
//! falls in proportion to the force and a force that reaches zero only
//! with the next model: over 20 to 40 ms the Hertzian curve, drawn from
//! one step, still reaches zero before the tissue lets go
//! (`validation/two_rate_compare.py` on the liver at 5 to 40 ms periods
//! measures both).
//!
//! # Release between steps
//!
//! A held cell lets go of the tool (the release rule of
//! [`crate::haptics::contact`]) when its normal reaction reaches zero, and
//! the force then loses the rest of its reaction, its shear: the tissue
//! under a no-slip tool is sheared, and on the liver's release each cell
//! that lets go turns the force sideways by up to 1 mN (4% of the peak)
//! within a tick. The step's linear model knows nothing of it until the
//! next model, one or two periods later. So at periods up to
//! [`SHORT_PERIOD_MAX_S`] the model also carries up to [`RELEASE_CELLS`]
//! held cells that are expected to let go ([`Release`]): those whose
//! normal reaction fell since the last step and, extrapolated along the
//! tool's last motion (on the coordinate `g = c + tau v` of the secant
//! below), reaches zero within [`RELEASE_HORIZON_STEPS`] such motions,
//! soonest first. Each carries its normal reaction `R_n`, its gradient
//! with `g` (the fall over the last step along the last motion) and its
//! shear. The tick evaluates `R_n(g)`, and past zero takes the shear out
//! of the force over the fall of [`RELEASE_RAMP_S`] of the step's speed,
//! so that a cell letting go is a ramp of two ticks, not a step.
//!
//! # Tilt
//!
//! The linear model keeps the step's force direction `n`: pressed or
//! released along itself, its force changes only along `n`. But as a
//! contact on a curved organ unloads, cells on one side unload first and
//! the force tilts. At periods up to [`SHORT_PERIOD_MAX_S`] the model
//! carries that tilt as a rank-one map `J = t u^T`: `u` the direction of
//! the tool's last motion (on `g`), `t` the change across `n` of the
//! reactions of the cells held in both steps, per metre of that motion,
//! at most `k_n`; the force at `g` gains `J (g - g_k)`. Only the cells
//! held in both steps count, and a step that engaged or let go of cells
//! teaches none: a cell that lets go is a [`Release`], and a cell engaged
//! moves its neighbours' reactions by more than the motion does. Learned
//! from the whole force change (a full 3 x 3 secant, or a direction
//! turning with the force's magnitude) the single cells that let go
//! taught the opposite turn (docs/decisions.md).
//!
//! # Touch between steps
//!
//! A tool that reaches the tissue between two physics steps is not missed:
//! the model also carries the deformed positions `q_i` of up to
//! [`PATCH_CELLS`] surface cells nearest the tool that are not held, and
//! each of them in contact (`|c - q_i| < r_c`, eq. 19) pushes with a
//! penalty `k_p (r_c - |c - q_i|)` along `(c - q_i) / |c - q_i|` until
//! the next step engages them. With no cell held, `k_p = k_cell = E h /
//! (1 - nu^2)`, the indentation stiffness of a punch of one cell on the
//! material. Next to a contact of `N` held cells a cell adds what one more
//! cell adds to a flat punch of the contact's area: a punch of radius `a`
//! has the stiffness `2 E* a` (`E* = E / (1 - nu^2)`), `N` cells of area
//! `h^2` make `pi a^2 = N h^2`, so `k(N) = 2 k_cell sqrt(N / pi)` and `k_p
//! = dk/dN = k_cell / sqrt(pi N)` ([`patch_cell_stiffness`]). The
//! steps' secant already carries the contact's stiffening as it grows; a
//! full `k_cell` for every cell the tool reaches counted it again, and over
//! a long period a pressing tool reaches a whole ring of them
//! (`validation/two_rate_compare.py` on the liver at a 40 ms period).
//!
//! # Minimum hold
//!
//! A cell the step engages jumps onto the tool by the distance `d` the tool
//! went into it since the last step, and the jump stays in its reaction for
//! a few steps (the minimum hold of [`crate::haptics::contact`]): in the
//! BDF2 velocity for two (`3 d / 2T`, then `-d / 2T`, then nothing), in the
//! acceleration for four. The single-rate tick holds a new cell for five
//! ticks, for the inertial part, which on a coarse grid at `T` = 1 ms
//! outweighs the tissue. At a physics period the inertial kick `M d / T^2`
//! weighs `M / (C T)` against the viscous one `C d / T` (`M`, `C` a cell's
//! mass and damping), a few hundredths on organ grids at 5 ms: there a
//! step of up to [`SHORT_PERIOD_MAX_S`] holds a new cell for
//! [`PHYSICS_MIN_HOLD_STEPS`] steps, blending it in over the viscous kick
//! alone, so a ring of cells that touches at once enters the force within
//! two periods instead of four (`validation/two_rate_compare.py` on
//! `scenarios/bench/soft-block-1khz.toml`). Where `M / (C T)` exceeds
//! [`INERTIA_KICK_RATIO`], and at longer periods, it keeps the scene's
//! hold: there each step engages more cells, and a cell weighed in over
//! three steps makes the steps' force changes lumpier, which the secant
//! below takes for stiffness (in real time on the bench liver, at 25-40
//! ms, press peaks ran higher: `hapticell run
//! scenarios/bench/liver-smooth-1khz.toml`).
//!
//! # No staircase
//!
//! A new model changes the force at a given position by what the tissue
//! did during the step (relaxation, newly engaged cells). The renderer
//! blends: for `n` ticks after a model arrives the force is `(1 - a)
//! F_old(c) + a F_new(c)`, `a` rising linearly from `1/n` to 1, `n` the
//! model's own period in ticks ([`ContactModel::period_s`],
//! [`BLEND_PERIODS`]; [`ForceRenderer::set_blend_ticks`] fixes it), so the
//! change is spread over the time until the next model.
//!
//! # Simulated time
//!
//! [`TwoRateScene`] runs both halves in one thread on a fixed schedule:
//! every `m` ticks a physics step of `m dt` starts from the tool centre of
//! that tick, and its model reaches the renderer `m` ticks later (a
//! physics thread whose step takes exactly its period). It is
//! deterministic, so `simulate` can check the two-rate force against the
//! single-rate one (`tests/haptics_two_rate.rs`).
//!
//! Pure computation: the real-time runtime puts the two halves on two
//! threads (`hapticell_rt::two_loop`).

// The rotations index rows and columns of several matrices at once.
#![allow(clippy::needless_range_loop)]

use crate::cnn::{Cnn, NodeId};
use crate::real::Real;
use crate::solver::{Method, SolveOptions};

use super::collision::dist2;
use super::force::ForcePipeline;
use super::metrics::SessionMetrics;
use super::scene::{Fault, HapticScene, TickOutput};

/// Surface cells near the tool that a [`ContactModel`] carries for contact
/// between physics steps.
pub const PATCH_CELLS: usize = 32;

/// The relaxation of a physics step in real time (`hapticell run`, the
/// demo): conjugate gradients preconditioned by a multigrid V-cycle
/// ([`Method::MgCg`]), whose iterations do not grow with the organ, to a
/// relative residual of 1e-3 (about what f32 resolves on a large organ,
/// `docs/solver.md`), at most 4 iterations, so that a step of a
/// 50,000-node liver stays near its period (`hapticell run
/// scenarios/bench/liver-smooth-1khz.toml` reports the steps' times; the
/// cell-update CG leaves that liver's smooth modes unconverged and its
/// force twice too stiff, `validation/two_rate_compare.py`).
pub const REALTIME_PHYSICS_SOLVE: SolveOptions = SolveOptions {
    tolerance: 1e-3,
    max_iterations: 4,
    method: Method::MgCg,
};

/// Least relaxation iterations of a physics step (multigrid CG,
/// [`Cnn::set_min_mgcg_iterations`]): a step whose start meets the
/// tolerance still relaxes once, so a held contact goes on towards its
/// equilibrium instead of stopping within the tolerance of it (in real
/// time, f32 at 1e-3, the held force stopped a few percent off;
/// `hapticell run scenarios/bench/liver-smooth-1khz.toml` and the force
/// in its hold).
pub const MIN_PHYSICS_ITERATIONS: usize = 1;

/// `s_0` of the secant update's weight, in grid spacings: a tool motion of
/// this much between two steps updates the stiffness estimate halfway.
pub const SECANT_SCALE_CELLS: f64 = 0.01;

/// The contact stiffness is at most this many times force over
/// indentation: twice the `3/2` of a Hertzian contact (`F ~ d^(3/2)`, so
/// `dF/dd = 3 F / 2 d`), and above a flat punch's `1`.
pub const HERTZ_MARGIN: f64 = 3.0;

/// A new contact model is blended in over this many of its periods
/// (module docs, "No staircase").
pub const BLEND_PERIODS: f64 = 1.0;

/// Steps a two-rate physics step holds a newly engaged cell for where its
/// inertia is negligible: the viscous part of the engagement's jump is out
/// of the BDF2 velocity from the third step on (module docs, "Minimum
/// hold").
pub const PHYSICS_MIN_HOLD_STEPS: u32 = 3;

/// The longest period (s) at which a physics step uses
/// [`PHYSICS_MIN_HOLD_STEPS`], and its model carries what it extrapolates
/// per cell from the last two steps: the cells about to let go, the tilt
/// and the Hertzian unloading ([`Unloading`]). At longer periods a cell
/// weighed in over three steps makes each step's force change lumpier,
/// which the contact model's secant takes for stiffness and carries over
/// the next period (module docs, "Minimum hold"), and a cell's reaction
/// extrapolated over two periods is no longer near its own
/// (`validation/two_rate_compare.py` on the liver at 20 and 40 ms).
pub const SHORT_PERIOD_MAX_S: f64 = 0.015;

/// The largest `M / (C T)` (a cell's mass over its damping and the
/// period) for which a physics step uses [`PHYSICS_MIN_HOLD_STEPS`]: the
/// inertial kick left at the third step (`1.75 M d / T^2`) is then at most
/// about a tenth of the viscous kick of the first (`1.5 C d / T`).
pub const INERTIA_KICK_RATIO: f64 = 0.1;

/// Held cells a [`ContactModel`] carries as about to let go (module docs,
/// "Release between steps").
pub const RELEASE_CELLS: usize = 16;

/// How far ahead a held cell's normal reaction is extrapolated to choose
/// the cells a model carries as about to let go, in the last step's tool
/// motions: a model is rendered from one period after its step to two,
/// and blended out over a third.
pub const RELEASE_HORIZON_STEPS: f64 = 3.0;

/// The time (s), at the last step's tool speed, over which a released
/// cell's shear leaves the rendered force: a few ticks, so that a cell's
/// letting go is no one-tick step (module docs, "Release between steps").
pub const RELEASE_RAMP_S: f64 = 0.002;

/// How a [`ContactModel`] renders a fall of its force (module docs,
/// "Unloading"): where the linear model lowers the force `F_k` along
/// itself by `D`, the force falls by `drop_n(|F_k|, D)`, with the linear
/// model's slope at `D = 0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Unloading {
    /// `|F_k| (1 - (1 - 2 D / 3 |F_k|)^(3/2))`: a Hertzian contact's (`F ~
    /// d^(3/2)`, whose stiffness falls as `F^(1/3)`), at zero force where
    /// the contact's indentation is gone, `D = 3 |F_k| / 2`.
    Hertzian,
    /// `|F_k| (1 - exp(-D / |F_k|))`: a stiffness that falls in proportion
    /// to the force, zero force only with the next model; for long
    /// periods, over which a line drawn from one step would overshoot to
    /// zero force well before the tissue lets go.
    #[default]
    Exponential,
}

impl Unloading {
    /// The fall of a force of magnitude `force_n` (N) where the linear
    /// model lowers it by `linear_n >= 0` (N).
    ///
    /// ```
    /// use hapticell_core::haptics::two_rate::Unloading;
    /// // The linear model's slope at the start ...
    /// assert!((Unloading::Hertzian.drop_n(1.0, 1e-6) - 1e-6).abs() < 1e-11);
    /// // ... and the whole force gone at 1.5 times the line's zero.
    /// assert_eq!(Unloading::Hertzian.drop_n(1.0, 1.5), 1.0);
    /// assert!(Unloading::Exponential.drop_n(1.0, 1.5) < 1.0);
    /// ```
    pub fn drop_n(self, force_n: f64, linear_n: f64) -> f64 {
        match self {
            Self::Hertzian => {
                let d = (1.0 - 2.0 * linear_n / (3.0 * force_n)).max(0.0);
                force_n * (1.0 - d * d.sqrt())
            }
            Self::Exponential => force_n * (1.0 - (-linear_n / force_n).exp()),
        }
    }
}

/// A held cell that a [`ContactModel`] expects to let go before the next
/// step: its normal reaction as a linear function of the tool's
/// coordinate, and its shear, which the force loses when it lets go.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Release {
    /// The cell's normal reaction after the step (N, compressive > 0).
    pub normal_n: f64,
    /// Its gradient with the tool's coordinate `g = c + tau v` (N/m): the
    /// normal reaction at `g` is `normal_n + gradient . (g - g_k)`.
    pub gradient_n_per_m: [f64; 3],
    /// The cell's share of the force on the tool across its normal (N):
    /// minus its reaction's tangential part.
    pub shear_n: [f64; 3],
    /// The fall of the normal reaction past zero over which the shear
    /// leaves the force (N; [`RELEASE_RAMP_S`] at the step's speed).
    pub ramp_n: f64,
}

impl Release {
    /// Nothing to let go.
    pub const NONE: Self = Self {
        normal_n: 0.0,
        gradient_n_per_m: [0.0; 3],
        shear_n: [0.0; 3],
        ramp_n: 0.0,
    };

    /// How much of the cell's shear is gone with the tool's coordinate
    /// moved by `moved` (m) from the step's: 0 while the normal reaction
    /// stays compressive, rising to 1 over [`Release::ramp_n`] past zero.
    pub fn released(&self, moved: [f64; 3]) -> f64 {
        let rn = self.normal_n + dot(self.gradient_n_per_m, moved);
        if rn >= 0.0 {
            0.0
        } else if self.ramp_n > 0.0 {
            (-rn / self.ramp_n).min(1.0)
        } else {
            1.0
        }
    }
}

/// A 3 x 3 matrix (row major).
pub type Mat3 = [[f64; 3]; 3];

/// The tool as a haptic tick read it: what a physics step starts from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolSample {
    /// The tool centre (m, scene frame).
    pub center_m: [f64; 3],
    /// Its velocity as the renderer's damping term sees it (m/s,
    /// over the last [`VELOCITY_WINDOW_S`]).
    pub velocity_m_s: [f64; 3],
}

impl ToolSample {
    /// No tick yet: NaN, which no step takes.
    pub const NONE: Self = Self {
        center_m: [f64::NAN; 3],
        velocity_m_s: [0.0; 3],
    };
}

impl Default for ToolSample {
    fn default() -> Self {
        Self::NONE
    }
}

/// The window of the tool velocity the renderer's damping term uses (s):
/// the tool centre's displacement over this time, divided by it. It lags
/// the velocity by half the window, half what a first-order low-pass of
/// the same time constant lags, with about the same noise from a
/// device's position resolution (module docs, "The contact model").
pub const VELOCITY_WINDOW_S: f64 = 0.005;

/// What the haptic side needs to compute the tissue's force near the tool
/// until the next physics step (module docs). Plain data: `Copy`, no
/// allocation, published through a wait-free buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactModel {
    /// Physics steps done when this model was made (0: no step yet).
    pub step: u64,
    /// Simulated time at the end of the step (s).
    pub time_s: f64,
    /// The step's time step (s): about when the next model arrives, and
    /// what a renderer blends a new model in over.
    pub period_s: f64,
    /// The tool centre the step used (m, scene frame).
    pub tool_m: [f64; 3],
    /// The tissue's force on the tool after the step (N, scene frame).
    pub force_n: [f64; 3],
    /// The contact stiffness `S = -dF/dc` (N/m), symmetric and positive
    /// semi-definite.
    pub stiffness_n_per_m: Mat3,
    /// The renderer's tool velocity at the tick whose tool sample
    /// the step took (m/s, `v_k` of the module docs).
    pub tool_velocity_m_s: [f64; 3],
    /// The tissue's Kelvin-Voigt relaxation time `tau` (s): the contact's
    /// damping as seen by the tool is `tau S` (module docs).
    pub relaxation_s: f64,
    /// Cells held by the tool after the step.
    pub held: u32,
    /// `r_c`, tool radius plus node radius (m).
    pub contact_radius_m: f64,
    /// Penalty stiffness of one patch cell (N/m): the cell's own with no
    /// cell held, less next to a held contact ([`patch_cell_stiffness`]).
    pub cell_stiffness_n_per_m: f64,
    /// Deformed positions of the nearest surface cells not held (m).
    pub patch_m: [[f64; 3]; PATCH_CELLS],
    /// How many of `patch_m` are set.
    pub patch_len: u32,
    /// The continuing contact's change of force across `F_k` per tool
    /// motion (N/m): the force at `g` gains `tilt (g - g_k)`.
    pub tilt_n_per_m: Mat3,
    /// Held cells expected to let go before the next step.
    pub releases: [Release; RELEASE_CELLS],
    /// How many of `releases` are set.
    pub release_len: u32,
    /// Largest displacement of a held cell (m).
    pub indentation_m: f64,
    /// How the force falls where the model unloads.
    pub unloading: Unloading,
    /// Set when the step faulted: the model renders zero.
    pub fault: Option<Fault>,
}

impl Default for ContactModel {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl ContactModel {
    /// No step yet: no contact, zero force everywhere.
    pub const EMPTY: Self = Self {
        step: 0,
        time_s: 0.0,
        period_s: 0.0,
        tool_m: [0.0; 3],
        force_n: [0.0; 3],
        stiffness_n_per_m: [[0.0; 3]; 3],
        tool_velocity_m_s: [0.0; 3],
        relaxation_s: 0.0,
        held: 0,
        contact_radius_m: 0.0,
        cell_stiffness_n_per_m: 0.0,
        patch_m: [[0.0; 3]; PATCH_CELLS],
        patch_len: 0,
        tilt_n_per_m: [[0.0; 3]; 3],
        releases: [Release::NONE; RELEASE_CELLS],
        release_len: 0,
        indentation_m: 0.0,
        unloading: Unloading::Exponential,
        fault: None,
    };

    /// The tissue's force on the tool with its centre at `c` (m, scene
    /// frame), and whether the tool touches (module docs).
    ///
    /// ```
    /// use hapticell_core::haptics::two_rate::ContactModel;
    /// let mut m = ContactModel::EMPTY;
    /// m.held = 4;
    /// m.tool_m = [0.0, 0.0, 0.01];
    /// m.force_n = [0.0, 0.0, 0.5];
    /// m.stiffness_n_per_m[2][2] = 100.0;
    /// // 1 mm deeper: 0.1 N more.
    /// let (f, touch) = m.force_at([0.0, 0.0, 0.009]);
    /// assert!(touch && (f[2] - 0.6).abs() < 1e-12);
    /// // 5 mm higher, where the line would reach zero: 0.5 N / e
    /// // ("Unloading" in the module docs); the next model lets go.
    /// let (f, _) = m.force_at([0.0, 0.0, 0.015]);
    /// assert!((f[2] - 0.5 / std::f64::consts::E).abs() < 1e-12);
    /// // Without cells held, nothing.
    /// m.held = 0;
    /// assert_eq!(m.force_at([0.0, 0.0, 0.009]), ([0.0; 3], false));
    /// ```
    pub fn force_at(&self, c: [f64; 3]) -> ([f64; 3], bool) {
        self.force_at_moving(c, self.tool_velocity_m_s)
    }

    /// [`ContactModel::force_at`] for a tool moving at `v` (m/s): the held
    /// cells' force also changes by the contact's damping, `-tau S (v -
    /// v_k)` with `v_k` the velocity the step's tool sample had
    /// (module docs).
    pub fn force_at_moving(&self, c: [f64; 3], v: [f64; 3]) -> ([f64; 3], bool) {
        if self.fault.is_some() {
            return ([0.0; 3], false);
        }
        let (mut f, mut touch) = ([0.0; 3], false);
        if self.held > 0 {
            let d = sub(c, self.tool_m);
            let dv = sub(v, self.tool_velocity_m_s);
            let moved: [f64; 3] = std::array::from_fn(|a| d[a] + self.relaxation_s * dv[a]);
            let mut s = mat_vec(&self.stiffness_n_per_m, moved);
            let len = norm(self.force_n);
            if len > 0.0 {
                // Unloading: the drop along the force follows `|F_k| (1 -
                // exp(-drop / |F_k|))` (module docs, "Unloading").
                let n = self.force_n.map(|x| x / len);
                let drop = dot(s, n);
                if drop > 0.0 {
                    let curved = self.unloading.drop_n(len, drop);
                    for a in 0..3 {
                        s[a] -= (drop - curved) * n[a];
                    }
                }
            }
            let tilt = mat_vec(&self.tilt_n_per_m, moved);
            let mut held: [f64; 3] = std::array::from_fn(|a| self.force_n[a] - s[a] + tilt[a]);
            if dot(held, self.force_n) > 0.0 {
                // Cells expected to let go take their shear with them
                // (module docs, "Release between steps").
                for r in &self.releases[..self.release_len as usize] {
                    let gone = r.released(moved);
                    for a in 0..3 {
                        held[a] -= gone * r.shear_n[a];
                    }
                }
                (f, touch) = (held, true);
            }
        }
        // Surface cells the tool reached since the step (not held by it).
        let (r_c, k) = (self.contact_radius_m, self.cell_stiffness_n_per_m);
        for q in &self.patch_m[..self.patch_len as usize] {
            let d2 = dist2(c, *q);
            if d2 < r_c * r_c {
                let d = d2.sqrt();
                if d > 1e-12 * r_c {
                    let push = k * (r_c - d) / d;
                    for a in 0..3 {
                        f[a] += push * (c[a] - q[a]);
                    }
                    touch = true;
                }
            }
        }
        if !f.iter().all(|x| x.is_finite()) {
            return ([0.0; 3], false);
        }
        (f, touch)
    }
}

/// A held cell's reaction after a step, kept for the next.
#[derive(Debug, Clone, Copy)]
struct CellReaction {
    /// The cell's node index.
    node: u32,
    /// Its normal reaction (N).
    normal_n: f64,
    /// Its reaction (N).
    reaction_n: [f64; 3],
}

/// The physics half: a [`HapticScene`] stepped at the physics period, and
/// the contact model made after each step (module docs).
#[derive(Debug, Clone)]
pub struct PhysicsSide<T: Real> {
    scene: HapticScene<T>,
    /// The contact stiffness along the force (N/m).
    normal_n_per_m: f64,
    /// The contact stiffness across the force (N/m).
    tangential_n_per_m: f64,
    /// The direction of the last nonzero force (unit).
    normal: [f64; 3],
    last: Option<([f64; 3], [f64; 3])>,
    steps: u64,
    time_s: f64,
    cell_stiffness_n_per_m: f64,
    max_stiffness_n_per_m: f64,
    secant_scale_m: f64,
    relaxation_s: f64,
    /// A cell's mass over its damping, the largest over the templates (s;
    /// module docs, "Minimum hold").
    inertia_s: f64,
    /// The tool centres of the last steps.
    tool_path: ToolPath,
    /// The held cells after the last step, sorted by node index.
    reactions: Vec<CellReaction>,
    /// The same being made for this step (kept for its capacity).
    next_reactions: Vec<CellReaction>,
    /// The continuing contact's force change across the force per tool
    /// motion (N/m, module docs, "Tilt").
    tilt_n_per_m: Mat3,
}

impl<T: Real> PhysicsSide<T> {
    /// The physics of `scene`; its network starts each step from the last
    /// state ([`Cnn::set_warm_start_extrapolation`]).
    pub fn new(mut scene: HapticScene<T>) -> Self {
        scene.cnn_mut().set_warm_start_extrapolation(false);
        scene
            .cnn_mut()
            .set_min_mgcg_iterations(MIN_PHYSICS_ITERATIONS);
        let grid = scene.cnn().grid();
        let h = grid.spacing_m();
        // The softest material sets the first-touch penalty: the patch
        // must not be stiffer than any tissue it stands for.
        let cell_k = grid
            .materials()
            .iter()
            .map(|m| {
                let nu = m.poisson();
                m.young() * h / (1.0 - nu * nu)
            })
            .filter(|k| k.is_finite() && *k > 0.0)
            .fold(f64::INFINITY, f64::min);
        let max_k = scene.config().device.max_stiffness_n_per_m;
        let cell_k = if cell_k.is_finite() {
            cell_k.min(max_k)
        } else {
            0.0
        };
        let relaxation_s = relaxation_time_s(scene.cnn());
        let inertia_s = inertia_time_s(scene.cnn());
        Self {
            normal_n_per_m: 0.0,
            tangential_n_per_m: 0.0,
            normal: [0.0, 0.0, 1.0],
            last: None,
            steps: 0,
            time_s: 0.0,
            cell_stiffness_n_per_m: cell_k,
            max_stiffness_n_per_m: max_k,
            secant_scale_m: SECANT_SCALE_CELLS * h,
            relaxation_s,
            inertia_s,
            tool_path: ToolPath::default(),
            reactions: Vec::with_capacity(scene.contact_capacity()),
            next_reactions: Vec::with_capacity(scene.contact_capacity()),
            tilt_n_per_m: [[0.0; 3]; 3],
            scene,
        }
    }

    /// The scene.
    pub fn scene(&self) -> &HapticScene<T> {
        &self.scene
    }

    /// The scene, to change loads or state between steps.
    pub fn scene_mut(&mut self) -> &mut HapticScene<T> {
        &mut self.scene
    }

    /// The network.
    pub fn cnn(&self) -> &Cnn<T> {
        self.scene.cnn()
    }

    /// Physics steps done.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Back to rest (the scene's reset) with a fresh stiffness estimate.
    pub fn reset(&mut self) {
        self.scene.reset();
        self.forget_stiffness();
        self.tool_path = ToolPath::default();
    }

    /// One physics step of `dt_s` with the tool where a haptic tick read it
    /// ([`ForceRenderer::tool_sample`]): the scene's collide, step and react, then the
    /// contact model. `out` receives the step's [`TickOutput`] (solve
    /// report, contacts, stage times). Allocates nothing.
    pub fn step(&mut self, tool: ToolSample, dt_s: f64, out: &mut TickOutput) -> ContactModel {
        let tool_center_m = tool.center_m;
        let short = dt_s <= SHORT_PERIOD_MAX_S;
        let scene_hold = self.scene.config().min_hold_ticks;
        let hold = if short && self.inertia_s <= INERTIA_KICK_RATIO * dt_s {
            PHYSICS_MIN_HOLD_STEPS.min(scene_hold)
        } else {
            scene_hold
        };
        self.scene.set_min_hold_steps(hold);
        *out = self.scene.physics_step(tool_center_m, dt_s);
        self.steps += 1;
        self.time_s += dt_s;
        // The tool's velocity as the step's BDF2 sees it: the held cells
        // follow the tool, so this is the velocity of the tissue's viscous
        // force in the step's result.
        let v_bdf = self.tool_path.push(tool_center_m, dt_s);
        let mut m = ContactModel {
            step: self.steps,
            time_s: self.time_s,
            period_s: dt_s,
            tool_m: tool_center_m,
            tool_velocity_m_s: tool.velocity_m_s,
            relaxation_s: self.relaxation_s,
            contact_radius_m: self.scene.contact_radius_m(),
            cell_stiffness_n_per_m: patch_cell_stiffness(self.cell_stiffness_n_per_m, out.contacts),
            unloading: if short {
                Unloading::Hertzian
            } else {
                Unloading::Exponential
            },
            ..ContactModel::EMPTY
        };
        if let Some(f) = out.fault {
            self.forget_stiffness();
            m.fault = Some(f);
            return m;
        }
        let f = out.raw_force_n;
        m.force_n = f;
        m.held = out.contacts as u32;
        m.indentation_m = out.indentation_m;
        if out.contacts > 0 {
            // On the tissue's own coordinate: a Kelvin-Voigt force follows
            // `c + tau v` (its damping is `tau` times its stiffness), so the
            // secant of the force over it is the stiffness alone, also
            // while the tool speeds up, stops or turns.
            let g = std::array::from_fn(|a| tool_center_m[a] + self.relaxation_s * v_bdf[a]);
            self.extrapolate_cells(tool_center_m, g, dt_s, short, &mut m);
            self.update_stiffness(g, f, out.contacts, out.indentation_m);
        } else {
            self.forget_stiffness();
        }
        m.stiffness_n_per_m = self.stiffness();
        self.fill_patch(tool_center_m, &mut m);
        m
    }

    /// The largest eigenvalue `S` may have with force `f` (N), `held`
    /// cells and indentation `d` (m): the device's stiffness, `held k_cell`
    /// and [`HERTZ_MARGIN`] `|f| / d` (module docs).
    fn stiffness_cap(&self, f: [f64; 3], held: usize, d: f64) -> f64 {
        let mut cap = (self.cell_stiffness_n_per_m * held as f64).min(self.max_stiffness_n_per_m);
        let h = self.scene.cnn().grid().spacing_m();
        // Below a hundredth of a cell the indentation says nothing.
        if d > 0.01 * h {
            cap = cap.min(HERTZ_MARGIN * norm(f) / d);
        }
        cap
    }

    /// No contact: the stiffness estimate starts afresh.
    fn forget_stiffness(&mut self) {
        self.normal_n_per_m = 0.0;
        self.tangential_n_per_m = 0.0;
        self.last = None;
        self.reactions.clear();
        self.tilt_n_per_m = [[0.0; 3]; 3];
    }

    /// The per-cell extrapolations of a step (module docs, "Release
    /// between steps" and "Tilt"): the held cells whose normal reactions,
    /// extrapolated along the tool's last motion from this step's and the
    /// last's, reach zero within [`RELEASE_HORIZON_STEPS`] such motions,
    /// soonest first, into `m.releases`, and the tilt learned from the
    /// cells held in both steps into `m.tilt_n_per_m`; neither where the
    /// period is not `short`, where the tilt starts afresh. The held
    /// cells' reactions are kept for the next step. `c` is the step's tool
    /// centre, `g` its coordinate `c + tau w` (m).
    fn extrapolate_cells(
        &mut self,
        c: [f64; 3],
        g: [f64; 3],
        dt_s: f64,
        short: bool,
        m: &mut ContactModel,
    ) {
        // The tool's last motion, where it moved enough to teach anything.
        let s0 = self.secant_scale_m * self.secant_scale_m;
        let motion = self
            .last
            .map(|(g0, _)| sub(g, g0))
            .map(|s| (s, dot(s, s)))
            .filter(|&(_, ss)| short && ss > s0);
        let hold = self.scene.min_hold_steps();
        let cnn = self.scene.cnn();
        let mut soonest = [f64::INFINITY; RELEASE_CELLS];
        let mut len = 0usize;
        // The change of the reactions of the cells held in both steps
        // (N), and how many such cells there are.
        let mut continuing = [0.0; 3];
        let mut both = 0usize;
        let prev_len = self.reactions.len();
        self.next_reactions.clear();
        for h in self.scene.held_cells() {
            let r = h.reaction(cnn, c);
            let key = h.node.index() as u32;
            if self.next_reactions.len() < self.next_reactions.capacity() {
                self.next_reactions.push(CellReaction {
                    node: key,
                    normal_n: r.normal_n,
                    reaction_n: r.reaction_n,
                });
            }
            let Some((s, ss)) = motion else { continue };
            // A cell in its minimum hold is still being weighed in; one
            // that does not push is in it (else the step let it go).
            if h.age_ticks < hold || r.normal_n.is_nan() || r.normal_n <= 0.0 {
                continue;
            }
            let Ok(j) = self.reactions.binary_search_by_key(&key, |e| e.node) else {
                continue;
            };
            // Held in both steps: fewer such cells than either step held
            // means the step engaged or let go of cells.
            both += 1;
            let last = self.reactions[j];
            if h.age_ticks > hold {
                for a in 0..3 {
                    continuing[a] += last.reaction_n[a] - r.reaction_n[a];
                }
            }
            let fall = last.normal_n - r.normal_n;
            if fall.is_nan() || fall <= 0.0 {
                continue;
            }
            // In last motions of the tool.
            let steps = r.normal_n / fall;
            if steps > RELEASE_HORIZON_STEPS {
                continue;
            }
            let n = r.normal;
            let release = Release {
                normal_n: r.normal_n,
                gradient_n_per_m: s.map(|x| -fall * x / ss),
                shear_n: std::array::from_fn(|a| -(r.reaction_n[a] - r.normal_n * n[a])),
                ramp_n: fall * RELEASE_RAMP_S / dt_s,
            };
            insert_least(&mut soonest, &mut m.releases, &mut len, steps, release);
        }
        m.release_len = len as u32;
        self.next_reactions.sort_unstable_by_key(|e| e.node);
        std::mem::swap(&mut self.reactions, &mut self.next_reactions);
        if !short {
            self.tilt_n_per_m = [[0.0; 3]; 3];
        }
        // A step that engaged or let go of cells moved its neighbours'
        // reactions by more than the motion: it teaches no tilt.
        let changed = both != prev_len || both != self.reactions.len();
        if let Some((s, ss)) = motion.filter(|_| !changed) {
            self.update_tilt(s, ss, continuing, s0);
        }
        m.tilt_n_per_m = self.tilt_n_per_m;
    }

    /// The tilt towards `t u^T` (module docs, "Tilt"): `t` the part across
    /// the force of `continuing` (N), the change of the cells held in both
    /// steps, per metre of the motion `s` (m, `ss = |s|^2`), at most
    /// `k_n`, weighted as the secant by `ss / (ss + s0)`.
    fn update_tilt(&mut self, s: [f64; 3], ss: f64, continuing: [f64; 3], s0: f64) {
        let n = self.normal;
        let along = dot(continuing, n);
        let cap = self.normal_n_per_m;
        let mut t: [f64; 3] = std::array::from_fn(|a| (continuing[a] - along * n[a]) / ss.sqrt());
        let len = norm(t);
        if len > cap {
            t = t.map(|x| x * cap / len);
        }
        let u = s.map(|x| x / ss.sqrt());
        let w = ss / (ss + s0);
        for i in 0..3 {
            for j in 0..3 {
                self.tilt_n_per_m[i][j] += w * (t[i] * u[j] - self.tilt_n_per_m[i][j]);
            }
        }
    }

    /// `S = k_n n n^T + k_t (I - n n^T)` (module docs).
    fn stiffness(&self) -> Mat3 {
        let (n, kn, kt) = (self.normal, self.normal_n_per_m, self.tangential_n_per_m);
        std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                let nn = n[i] * n[j];
                let identity = if i == j { 1.0 } else { 0.0 };
                kn * nn + kt * (identity - nn)
            })
        })
    }

    /// The secant update of `k_n` and `k_t` (module docs).
    fn update_stiffness(&mut self, c: [f64; 3], f: [f64; 3], held: usize, indentation_m: f64) {
        let len = norm(f);
        if len > 0.0 {
            self.normal = f.map(|x| x / len);
        }
        let cap = self.stiffness_cap(f, held, indentation_m);
        match self.last {
            // First step in contact: the held cells as penalty cells along
            // the force, until the secant knows better.
            None => {
                self.normal_n_per_m = if len > 0.0 { cap } else { 0.0 };
                self.tangential_n_per_m = 0.0;
            }
            Some((c0, f0)) => {
                let (s, y, n) = (sub(c, c0), sub(f0, f), self.normal);
                let s0 = self.secant_scale_m * self.secant_scale_m;
                let (sn, yn) = (dot(s, n), dot(y, n));
                if sn != 0.0 {
                    let w = sn * sn / (sn * sn + s0);
                    self.normal_n_per_m += w * (yn / sn - self.normal_n_per_m);
                }
                let st: [f64; 3] = std::array::from_fn(|a| s[a] - sn * n[a]);
                let yt: [f64; 3] = std::array::from_fn(|a| y[a] - yn * n[a]);
                let tt = dot(st, st);
                if tt > 0.0 {
                    let w = tt / (tt + s0);
                    self.tangential_n_per_m += w * (dot(yt, st) / tt - self.tangential_n_per_m);
                }
                let clamp = |k: f64| {
                    if k.is_finite() {
                        k.clamp(0.0, cap)
                    } else {
                        0.0
                    }
                };
                self.normal_n_per_m = clamp(self.normal_n_per_m);
                self.tangential_n_per_m = clamp(self.tangential_n_per_m);
            }
        }
        self.last = Some((c, f));
    }

    /// The nearest surface cells to `c` not held, into `m.patch_m`.
    fn fill_patch(&self, c: [f64; 3], m: &mut ContactModel) {
        let r_c = m.contact_radius_m;
        // Cells the tool can reach before the next model: within a
        // contact radius and two cells.
        let reach = r_c + 2.0 * self.scene.cnn().grid().spacing_m();
        let (min, max) = (c.map(|x| x - reach), c.map(|x| x + reach));
        let mut dist = [f64::INFINITY; PATCH_CELLS];
        let mut len = 0usize;
        let cnn = self.scene.cnn();
        let held = |n: NodeId| self.scene.is_held(n);
        self.scene.surface_index().query(min, max, |n, rest| {
            if held(n) {
                return;
            }
            let u = cnn.displacement(n);
            let q = [rest[0] + u[0], rest[1] + u[1], rest[2] + u[2]];
            let d = dist2(c, q);
            if d.is_nan() || d > reach * reach {
                return;
            }
            insert_least(&mut dist, &mut m.patch_m, &mut len, d, q);
        });
        m.patch_len = len as u32;
    }
}

/// Keeps the `N` items of least key, sorted by it: `item` with `key` into
/// the first `len` of `keys` and `items`, the last dropped when full.
fn insert_least<I: Copy, const N: usize>(
    keys: &mut [f64; N],
    items: &mut [I; N],
    len: &mut usize,
    key: f64,
    item: I,
) {
    if *len < N {
        *len += 1;
    } else if key >= keys[N - 1] {
        return;
    }
    let mut i = *len - 1;
    while i > 0 && keys[i - 1] > key {
        keys[i] = keys[i - 1];
        items[i] = items[i - 1];
        i -= 1;
    }
    keys[i] = key;
    items[i] = item;
}

/// The penalty stiffness (N/m) of a surface cell the tool reaches between
/// steps next to `held` held cells, `k_cell` (N/m) that of one cell on its
/// own: `k_cell / sqrt(pi held)`, what one more cell adds to a flat punch
/// of `held` cells' area, and `k_cell` with none held (module docs, "Touch
/// between steps").
///
/// ```text
/// k(N) = 2 E* a = 2 k_cell sqrt(N / pi)  (pi a^2 = N h^2)   =>   dk/dN = k_cell / sqrt(pi N)
/// ```
pub fn patch_cell_stiffness(k_cell_n_per_m: f64, held: usize) -> f64 {
    if held == 0 {
        k_cell_n_per_m
    } else {
        k_cell_n_per_m / (std::f64::consts::PI * held as f64).sqrt()
    }
}

/// The tool centres of the last two physics steps (m) and the time step
/// between them (s): what the BDF2 velocity of the next step needs.
#[derive(Debug, Clone, Copy, Default)]
struct ToolPath {
    last: Option<[f64; 3]>,
    before: Option<([f64; 3], f64)>,
}

impl ToolPath {
    /// Takes the centre `c` a step of `dt_s` reached and returns its
    /// velocity (m/s) by the variable-step BDF2 formula of [`Cnn::step`]
    /// ([`crate::solver::bdf2_weights`] of the ratio of this step to the
    /// last); the backward difference where the solver restarts BDF2 too
    /// (no step before the last, or a ratio it does not take); zero on the
    /// first step.
    fn push(&mut self, c: [f64; 3], dt_s: f64) -> [f64; 3] {
        let v = match (self.last, self.before) {
            (None, _) => [0.0; 3],
            (Some(c1), before) => {
                match before
                    .and_then(|(c2, h1)| Some((c2, crate::solver::bdf2_weights(dt_s / h1)?)))
                {
                    Some((c2, [a0, a1, a2])) => {
                        std::array::from_fn(|i| (a0 * c[i] - a1 * c1[i] + a2 * c2[i]) / dt_s)
                    }
                    None => std::array::from_fn(|i| (c[i] - c1[i]) / dt_s),
                }
            }
        };
        self.before = self.last.map(|c1| (c1, dt_s));
        self.last = Some(c);
        v
    }
}

/// The network's Kelvin-Voigt relaxation time (s): the ratio of the
/// viscous to the elastic templates' centre blocks (traces), the largest
/// over its templates (zero without viscosity).
fn relaxation_time_s<T: Real>(cnn: &Cnn<T>) -> f64 {
    let trace = centre_trace::<T>;
    cnn.elastic
        .iter()
        .zip(&cnn.viscous)
        .map(|(k, c)| {
            let (tk, tc) = (trace(k), trace(c));
            if tk > 0.0 && tc.is_finite() {
                tc / tk
            } else {
                0.0
            }
        })
        .fold(0.0, f64::max)
}

/// The trace of a template's centre block (its node's own 3 x 3 coupling).
fn centre_trace<T: Real>(t: &[T]) -> f64 {
    use crate::template::CENTER;
    (0..3).map(|a| t[9 * CENTER + 4 * a].to_f64x()).sum()
}

/// A cell's mass over its damping (s): the templates' mass over their
/// viscous centre block (a third of its trace), the largest over the
/// templates with mass; infinite without viscosity (module docs, "Minimum
/// hold").
fn inertia_time_s<T: Real>(cnn: &Cnn<T>) -> f64 {
    let damping = |t: &[T]| centre_trace(t) / 3.0;
    cnn.viscous
        .iter()
        .zip(&cnn.mass)
        .filter(|(_, m)| m.to_f64x() != 0.0)
        .map(|(c, m)| {
            let (c, m) = (damping(c), m.to_f64x());
            if c > 0.0 && m.is_finite() {
                m / c
            } else {
                f64::INFINITY
            }
        })
        .fold(0.0, f64::max)
}

/// The haptic half: the latest contact models, evaluated at the tool every
/// tick, blended, through the force pipeline (module docs).
#[derive(Debug, Clone)]
pub struct ForceRenderer {
    pipeline: ForcePipeline,
    metrics: SessionMetrics,
    current: ContactModel,
    previous: ContactModel,
    since_new_ticks: u64,
    /// Ticks a new model is blended in over; `None`: over the model's
    /// period.
    blend_ticks: Option<u32>,
    last_raw_n: [f64; 3],
    last_tool_m: [f64; 3],
    in_contact: bool,
    /// The tool's velocity over the last [`VELOCITY_WINDOW_S`] (m/s).
    velocity_m_s: [f64; 3],
    /// The tool centres of the last ticks (m): a ring, `history_head` the
    /// next to write, `history_len` of them set.
    history_m: [[f64; 3]; VELOCITY_HISTORY],
    history_len: usize,
    history_head: usize,
}

/// Tool centres a [`ForceRenderer`] keeps for its velocity: a
/// [`VELOCITY_WINDOW_S`] of ticks down to 0.08 ms.
const VELOCITY_HISTORY: usize = 64;

impl ForceRenderer {
    /// A renderer with the pipeline and metrics of `scene`'s configuration.
    pub fn for_scene<T: Real>(scene: &HapticScene<T>) -> Self {
        let cfg = scene.config();
        Self {
            pipeline: ForcePipeline::new(cfg.pipeline, cfg.device),
            metrics: SessionMetrics::new(cfg.safe_force_n),
            current: ContactModel::EMPTY,
            previous: ContactModel::EMPTY,
            since_new_ticks: 0,
            blend_ticks: None,
            last_raw_n: [0.0; 3],
            last_tool_m: [f64::NAN; 3],
            in_contact: false,
            velocity_m_s: [0.0; 3],
            history_m: [[0.0; 3]; VELOCITY_HISTORY],
            history_len: 0,
            history_head: 0,
        }
    }

    /// Ticks over which a new model is blended in (at least 1: no blend);
    /// by default each model is blended in over its own period
    /// ([`ContactModel::period_s`]).
    pub fn set_blend_ticks(&mut self, ticks: u32) {
        self.blend_ticks = Some(ticks.max(1));
    }

    /// The session metrics of the rendered force.
    pub fn metrics(&self) -> &SessionMetrics {
        &self.metrics
    }

    /// Starts the session metrics afresh.
    pub fn reset_metrics(&mut self) {
        self.metrics = SessionMetrics::new(self.metrics.safe_force_n);
    }

    /// The model in use.
    pub fn model(&self) -> &ContactModel {
        &self.current
    }

    /// Ticks since the model in use arrived.
    pub fn model_age_ticks(&self) -> u64 {
        self.since_new_ticks
    }

    /// Takes `model` if it is newer than the one in use (by its step).
    pub fn set_model(&mut self, model: &ContactModel) {
        if model.step != self.current.step {
            self.previous = self.current;
            self.current = *model;
            self.since_new_ticks = 0;
        }
    }

    /// Zero force, no models, a fresh ramp-in (a reset of the session).
    pub fn reset(&mut self) {
        self.pipeline.reset();
        self.current = ContactModel::EMPTY;
        self.previous = ContactModel::EMPTY;
        self.since_new_ticks = 0;
        self.last_raw_n = [0.0; 3];
        self.in_contact = false;
        self.velocity_m_s = [0.0; 3];
        self.history_len = 0;
        self.history_head = 0;
    }

    /// The tool's velocity for the damping term (m/s): its centre's
    /// displacement over the last [`VELOCITY_WINDOW_S`] (fewer ticks at
    /// the start), over that time.
    fn track_velocity(&mut self, c: [f64; 3], dt_s: f64) {
        let n = ((VELOCITY_WINDOW_S / dt_s).round() as usize).clamp(1, VELOCITY_HISTORY - 1);
        if self.history_len > 0 {
            let back = n.min(self.history_len);
            let c0 =
                self.history_m[(self.history_head + VELOCITY_HISTORY - back) % VELOCITY_HISTORY];
            for a in 0..3 {
                self.velocity_m_s[a] = (c[a] - c0[a]) / (back as f64 * dt_s);
            }
        }
        self.history_m[self.history_head] = c;
        self.history_head = (self.history_head + 1) % VELOCITY_HISTORY;
        self.history_len = (self.history_len + 1).min(VELOCITY_HISTORY);
    }

    /// Stage 1, read: the device position in the scene and the tool
    /// centre (the proxy when coupled), and the tool's velocity;
    /// remembered for the physics ([`ForceRenderer::tool_sample`]).
    pub fn read(&mut self, device_m: [f64; 3], dt_s: f64) -> ([f64; 3], [f64; 3]) {
        let device_scene = self.pipeline.to_scene(device_m);
        let c = self
            .pipeline
            .tool_center(device_scene, self.last_raw_n, self.in_contact, dt_s);
        self.last_tool_m = c;
        self.track_velocity(c, dt_s);
        (device_scene, c)
    }

    /// The tool of the last tick, centre (m, scene frame; NaN before the
    /// first) and velocity: what the physics steps with.
    pub fn tool_sample(&self) -> ToolSample {
        ToolSample {
            center_m: self.last_tool_m,
            velocity_m_s: self.velocity_m_s,
        }
    }

    /// One haptic tick after [`ForceRenderer::read`]: the blended model at
    /// `c` through the force pipeline. Allocates nothing; its cost does not
    /// depend on the model's size.
    pub fn render(&mut self, device_scene: [f64; 3], c: [f64; 3], dt_s: f64) -> TickOutput {
        let mut out = TickOutput {
            tool_center_m: c,
            ..TickOutput::default()
        };
        let v = self.velocity_m_s;
        let (f_new, touch_new) = self.current.force_at_moving(c, v);
        let n = match self.blend_ticks {
            Some(n) => u64::from(n),
            None => (BLEND_PERIODS * self.current.period_s / dt_s)
                .round()
                .clamp(1.0, 1e6) as u64,
        };
        let a = ((self.since_new_ticks + 1).min(n) as f64) / n as f64;
        let (raw, touch) = if a < 1.0 {
            let (f_old, touch_old) = self.previous.force_at_moving(c, v);
            (
                std::array::from_fn(|i| (1.0 - a) * f_old[i] + a * f_new[i]),
                touch_old || touch_new,
            )
        } else {
            (f_new, touch_new)
        };
        self.since_new_ticks = self.since_new_ticks.saturating_add(1);
        out.fault = self.current.fault;
        out.raw_force_n = raw;
        out.contact = touch && out.fault.is_none();
        out.contacts = self.current.held as usize;
        out.indentation_m = self.current.indentation_m;
        if out.fault.is_some() {
            self.pipeline.zero();
            self.last_raw_n = [0.0; 3];
            self.in_contact = false;
            self.metrics
                .record([0.0; 3], [0.0; 3], false, 0.0, true, dt_s);
            return out;
        }
        out.stages = self
            .pipeline
            .render(raw, c, device_scene, out.contact, dt_s);
        out.force_n = out.stages.output_n;
        self.last_raw_n = raw;
        self.in_contact = out.contact;
        self.metrics.record(
            out.force_n,
            raw,
            out.contact,
            out.indentation_m,
            false,
            dt_s,
        );
        out
    }

    /// [`ForceRenderer::read`] then [`ForceRenderer::render`].
    pub fn tick(&mut self, device_m: [f64; 3], dt_s: f64) -> TickOutput {
        if !(device_m.iter().all(|x| x.is_finite()) && dt_s.is_finite() && dt_s > 0.0) {
            self.pipeline.zero();
            self.metrics
                .record([0.0; 3], [0.0; 3], false, 0.0, true, dt_s.max(0.0));
            return TickOutput {
                fault: Some(Fault::NonFiniteInput),
                ..TickOutput::default()
            };
        }
        let (device_scene, c) = self.read(device_m, dt_s);
        self.render(device_scene, c, dt_s)
    }
}

/// Both halves in one thread on a fixed schedule, in simulated time
/// (module docs, "Simulated time"): deterministic.
#[derive(Debug, Clone)]
pub struct TwoRateScene<T: Real> {
    physics: PhysicsSide<T>,
    renderer: ForceRenderer,
    period_ticks: u32,
    ticks: u64,
    pending: Option<ContactModel>,
    last_step: TickOutput,
}

impl<T: Real> TwoRateScene<T> {
    /// `scene` stepped every `period_ticks` haptic ticks (at least 1), the
    /// force rendered every tick, new models blended over a period.
    pub fn new(scene: HapticScene<T>, period_ticks: u32) -> Self {
        let period_ticks = period_ticks.max(1);
        let renderer = ForceRenderer::for_scene(&scene);
        Self {
            physics: PhysicsSide::new(scene),
            renderer,
            period_ticks,
            ticks: 0,
            pending: None,
            last_step: TickOutput::default(),
        }
    }

    /// The physics half.
    pub fn physics(&self) -> &PhysicsSide<T> {
        &self.physics
    }

    /// The physics half, mutably.
    pub fn physics_mut(&mut self) -> &mut PhysicsSide<T> {
        &mut self.physics
    }

    /// The haptic half.
    pub fn renderer(&self) -> &ForceRenderer {
        &self.renderer
    }

    /// Ticks over which a new model is blended in (default: a period).
    pub fn set_blend_ticks(&mut self, ticks: u32) {
        self.renderer.set_blend_ticks(ticks);
    }

    /// Haptic ticks per physics step.
    pub fn period_ticks(&self) -> u32 {
        self.period_ticks
    }

    /// The output of the last physics step (its solve report and stages).
    pub fn last_step(&self) -> &TickOutput {
        &self.last_step
    }

    /// One haptic tick with the device at `device_m` (m, device frame).
    /// On every `period_ticks`-th tick the model of the step started a
    /// period ago is handed over and a new step of `period_ticks * dt_s`
    /// starts from this tick's tool centre. The output's `solve` is that
    /// step's report on those ticks, the default otherwise.
    pub fn tick(&mut self, device_m: [f64; 3], dt_s: f64) -> TickOutput {
        if !(device_m.iter().all(|x| x.is_finite()) && dt_s.is_finite() && dt_s > 0.0) {
            return self.renderer.tick(device_m, dt_s);
        }
        let (device_scene, c) = self.renderer.read(device_m, dt_s);
        let starts = self.ticks.is_multiple_of(u64::from(self.period_ticks));
        self.ticks += 1;
        let mut solve = Default::default();
        if starts {
            if let Some(m) = self.pending.take() {
                self.renderer.set_model(&m);
            }
            let period = f64::from(self.period_ticks) * dt_s;
            let m = self
                .physics
                .step(self.renderer.tool_sample(), period, &mut self.last_step);
            solve = self.last_step.solve;
            self.pending = Some(m);
        }
        let mut out = self.renderer.render(device_scene, c, dt_s);
        out.solve = solve;
        out
    }

    /// Clears the session metrics of the rendered force.
    pub fn reset_metrics(&mut self) {
        self.renderer.reset_metrics();
    }

    /// Back to rest: both halves.
    pub fn reset(&mut self) {
        self.physics.reset();
        self.renderer.reset();
        self.pending = None;
        self.ticks = 0;
    }
}

#[inline]
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

#[inline]
fn mat_vec(m: &Mat3, v: [f64; 3]) -> [f64; 3] {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 x 2 x 2 block of liver under a 5 mm tool.
    fn tiny_scene() -> HapticScene<f64> {
        use crate::{CnnParams, Grid, Material};
        let grid = Grid::new_box([0.0; 3], 0.01, [2, 2, 2], Material::liver()).unwrap();
        let cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
        HapticScene::new(cnn, super::super::SceneConfig::new(0.005)).unwrap()
    }

    /// The stiffness is learned in the frame of the force: a force
    /// change across the force that the tool's motion does not explain
    /// (a cell released on one side) is not taken for a coupling that
    /// would turn the force sideways as the tool presses on.
    #[test]
    fn the_stiffness_learns_no_coupling_from_a_sideways_change() {
        let scene = tiny_scene();
        let mut p = PhysicsSide::new(scene);
        // A force tilted from +z towards +x, growing by 20 N/m along itself
        // as the tool goes down 0.1 mm per step, with a sideways (y) change
        // of 1 mN, alternating in sign, from something else.
        let n = [0.6, 0.0, 0.8];
        let (k, dz) = (20.0, 1e-4);
        for i in 0..20 {
            let c = [0.0, 0.0, -dz * f64::from(i)];
            let grow = k * dz * f64::from(i) * n[2];
            let side = if i % 2 == 0 { 1e-3 } else { -1e-3 };
            let f = [n[0] * (0.1 + grow), side, n[2] * (0.1 + grow)];
            p.update_stiffness(c, f, 50, 1e-3);
        }
        let s = p.stiffness();
        // Down 1 mm: the force grows along itself, by k (n . e_z) per m.
        let df: [f64; 3] = std::array::from_fn(|a| s[a][2] * 1e-3);
        // The y part is the force's own tilt towards y (under 1%), not the
        // 1 mN per 0.1 mm a full secant would learn (20 N/m, all of it).
        assert!(df[1].abs() < 0.02 * norm(df), "sideways coupling {df:?}");
        let along = dot(df, n) / 1e-3;
        assert!(
            (along - k * n[2]).abs() < 0.05 * k,
            "normal stiffness {s:?}"
        );
        // The matrix is symmetric (a conservative spring).
        for a in 0..3 {
            for b in 0..3 {
                assert!((s[a][b] - s[b][a]).abs() < 1e-12);
            }
        }
    }

    /// The steps' BDF2 velocity is exact for a tool path quadratic in time,
    /// also over uneven steps (the solver's formula is second order).
    #[test]
    fn the_tool_path_velocity_is_the_solvers_bdf2() {
        let path = |t: f64| [0.3 * t * t + 0.01 * t, -0.2 * t, 0.0];
        let speed = |t: f64| [0.6 * t + 0.01, -0.2, 0.0];
        let mut tool = ToolPath::default();
        assert_eq!(tool.push(path(0.0), 0.01), [0.0; 3]);
        let mut t = 0.0;
        for (k, dt) in [0.01, 0.015, 0.02, 0.01, 0.012].into_iter().enumerate() {
            t += dt;
            let v = tool.push(path(t), dt);
            // The first difference has no step before it: backward Euler.
            if k > 0 {
                for a in 0..3 {
                    assert!((v[a] - speed(t)[a]).abs() < 1e-12, "{v:?} at {t}");
                }
            }
        }
    }

    /// A physics step of up to 15 ms holds a new cell for three steps where
    /// the cell's inertia is small against its damping at the step's
    /// period, and for the scene's five where it is not and at longer
    /// periods (module docs, "Minimum hold"): 1 cm
    /// cells of liver have `M / C` of about 0.25 ms, a twentieth of a 5 ms
    /// period and a quarter of a 1 ms one.
    #[test]
    fn the_physics_hold_follows_the_inertia_of_a_cell() {
        let mut p = PhysicsSide::new(tiny_scene());
        let inertia = inertia_time_s(p.cnn());
        assert!(inertia > 1e-4 && inertia < 5e-4, "M / C = {inertia} s");
        let above = ToolSample {
            center_m: [0.01, 0.01, 0.05],
            velocity_m_s: [0.0; 3],
        };
        let mut out = TickOutput::default();
        p.step(above, 5e-3, &mut out);
        assert_eq!(p.scene().min_hold_steps(), PHYSICS_MIN_HOLD_STEPS);
        p.step(above, 1e-3, &mut out);
        assert_eq!(p.scene().min_hold_steps(), 5);
        // Longer than the short-hold periods: the scene's hold too.
        p.step(above, 2.0 * SHORT_PERIOD_MAX_S, &mut out);
        assert_eq!(p.scene().min_hold_steps(), 5);
    }

    /// A cell reached next to a held contact adds what one more cell adds
    /// to a flat punch of the contact's area, so the cells reached one by
    /// one build up the punch's `2 k_cell sqrt(N / pi)`, not `N k_cell`
    /// (module docs, "Touch between steps").
    #[test]
    fn a_cell_reached_next_to_a_contact_adds_the_punchs_growth() {
        let k_cell = 6.5;
        assert_eq!(patch_cell_stiffness(k_cell, 0), k_cell);
        let n = 400;
        // The first cell is the punch of one cell; each next adds k_p(N).
        let grown: f64 = k_cell
            + (1..n)
                .map(|held| patch_cell_stiffness(k_cell, held))
                .sum::<f64>();
        let punch = 2.0 * k_cell * (n as f64 / std::f64::consts::PI).sqrt();
        assert!(
            (grown / punch - 1.0).abs() < 0.05,
            "{grown} against {punch} N/m"
        );
        assert!(grown < 0.1 * n as f64 * k_cell);
    }

    /// A held model along +z: 1 N at the step's tool, 100 N/m.
    fn pressed_model() -> ContactModel {
        let mut m = ContactModel::EMPTY;
        m.held = 10;
        m.force_n = [0.0, 0.0, 1.0];
        m.stiffness_n_per_m[2][2] = 100.0;
        m
    }

    /// A cell expected to let go keeps its shear in the force while its
    /// extrapolated normal reaction pushes, and takes it out over the ramp
    /// once that reaction is past zero, continuously (module docs,
    /// "Release between steps").
    #[test]
    fn a_cell_that_lets_go_takes_its_shear_over_the_ramp() {
        let mut m = pressed_model();
        // 0.1 N of normal reaction falling by 10 N/m as the tool rises
        // (zero 10 mm up), 50 mN of shear along x, gone over 2 mN more.
        m.releases[0] = Release {
            normal_n: 0.1,
            gradient_n_per_m: [0.0, 0.0, -10.0],
            shear_n: [0.05, 0.0, 0.0],
            ramp_n: 0.002,
        };
        m.release_len = 1;
        let x_at = |z: f64| m.force_at_moving([0.0, 0.0, z], [0.0; 3]).0[0];
        assert_eq!(x_at(0.0), 0.0);
        assert_eq!(x_at(0.0099), 0.0);
        // Half-way down the ramp (1 mN past zero), half the shear is gone.
        assert!((x_at(0.0101) + 0.025).abs() < 1e-12, "{}", x_at(0.0101));
        assert!((x_at(0.0103) + 0.05).abs() < 1e-12);
        // Continuous: no jump between positions 10 um apart.
        let steps: Vec<f64> = (0..400).map(|i| x_at(f64::from(i) * 1e-5)).collect();
        let jump = steps
            .windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .fold(0.0, f64::max);
        assert!(jump <= 0.05 * 0.051, "largest change {jump} N");
    }

    /// The tilt turns the force across itself along the tool's last motion
    /// only (module docs, "Tilt").
    #[test]
    fn the_tilt_turns_the_force_along_the_last_motion() {
        let mut m = pressed_model();
        // Rising (u = +z) turns the force towards -y by 20 N/m.
        m.tilt_n_per_m[1][2] = -20.0;
        let (up, _) = m.force_at_moving([0.0, 0.0, 1e-3], [0.0; 3]);
        assert!((up[1] + 0.02).abs() < 1e-12, "{up:?}");
        let (side, _) = m.force_at_moving([1e-3, 0.0, 0.0], [0.0; 3]);
        assert_eq!(side[1], 0.0);
    }

    /// A new model is blended in over its own period, by default: a
    /// 10 ms model at 1 ms ticks moves the force a tenth of the way on
    /// its first tick and all of it by its tenth.
    #[test]
    fn a_new_model_is_blended_in_over_its_period() {
        let scene = tiny_scene();
        let mut r = ForceRenderer::for_scene(&scene);
        let dt = 1e-3;
        let device = [0.01, 0.01, 0.03];
        let (_, c) = r.read(device, dt);
        let model = |step, fz| ContactModel {
            step,
            period_s: 0.01,
            tool_m: c,
            force_n: [0.0, 0.0, fz],
            held: 1,
            ..ContactModel::EMPTY
        };
        let raw = |r: &mut ForceRenderer| {
            let (ds, c) = r.read(device, dt);
            r.render(ds, c, dt).raw_force_n[2]
        };
        r.set_model(&model(1, 1.0));
        for _ in 0..10 {
            raw(&mut r);
        }
        assert!((raw(&mut r) - 1.0).abs() < 1e-12);
        r.set_model(&model(2, 2.0));
        let first = raw(&mut r);
        assert!((first - 1.1).abs() < 1e-9, "first blended tick {first}");
        for _ in 0..8 {
            raw(&mut r);
        }
        let tenth = raw(&mut r);
        assert!((tenth - 2.0).abs() < 1e-12, "tenth tick {tenth}");
        // A fixed blend overrides the model's period.
        r.set_blend_ticks(1);
        r.set_model(&model(3, 3.0));
        assert!((raw(&mut r) - 3.0).abs() < 1e-12);
    }

    /// The model's `v_k` is the renderer's own velocity at the
    /// tool sample the step took, whatever the step's time step: a tool
    /// moving steadily feels no damping force from a step that took longer
    /// than its period (the tool moved over more than `dt` in real time).
    #[test]
    fn a_late_step_makes_no_damping_force() {
        let scene = tiny_scene();
        let mut r = ForceRenderer::for_scene(&scene);
        let mut p = PhysicsSide::new(scene);
        let dt = 1e-3;
        let at = |i: u32| [0.01, 0.01, 0.03 - 1e-5 * f64::from(i)];
        for i in 0..40 {
            r.read(at(i), dt);
        }
        let sample = r.tool_sample();
        let mut out = TickOutput::default();
        // 20 ticks of motion stepped as 10 ms.
        let m = p.step(sample, 0.01, &mut out);
        assert_eq!(m.tool_velocity_m_s, sample.velocity_m_s);
        assert!((sample.velocity_m_s[2] + 1e-2).abs() < 1e-3, "{sample:?}");
        // Still moving at that velocity: the held force is F_k less the
        // stiffness over the motion alone.
        let mut held = m;
        held.held = 1;
        held.force_n = [0.0, 0.0, 1.0];
        held.stiffness_n_per_m[2][2] = 100.0;
        held.relaxation_s = 0.05;
        let (f, _) = held.force_at_moving(held.tool_m, sample.velocity_m_s);
        assert!((f[2] - 1.0).abs() < 1e-12, "{f:?}");
    }

    #[test]
    fn a_model_never_pulls_and_the_patch_pushes_out() {
        let mut m = ContactModel::EMPTY;
        m.contact_radius_m = 0.01;
        m.cell_stiffness_n_per_m = 50.0;
        m.patch_m[0] = [0.0, 0.0, 0.0];
        m.patch_len = 1;
        // 2 mm into one patch cell from above: 50 N/m x 2 mm upward.
        let (f, touch) = m.force_at([0.0, 0.0, 0.008]);
        assert!(
            touch && f[0] == 0.0 && f[1] == 0.0 && (f[2] - 0.1).abs() < 1e-12,
            "{f:?}"
        );
        assert_eq!(m.force_at([0.0, 0.0, 0.011]), ([0.0; 3], false));
        m.fault = Some(Fault::NonFiniteState);
        assert_eq!(m.force_at([0.0, 0.0, 0.008]), ([0.0; 3], false));
    }
}
