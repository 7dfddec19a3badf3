//! Touching the tissue: tool collision, contact, and the force the user
//! feels (paper section 5, Fig. 11-12).
//!
//! A tool sphere collides with the node spheres (eq. 19,
//! [`collision`]); the touched cells are carried to the tool's surface and
//! held while the tool pushes ([`contact`]); the network spreads the
//! displacement through the volume; the tissue's reaction on the held cells
//! is the force on the tool, which the force pipeline ([`force`]) makes safe
//! for the device ([`device`]). [`scene::HapticScene`] does one tick of all
//! of it; [`two_rate`] splits it into a physics step at its own period
//! and a haptic tick that renders a contact model; [`metrics`] keeps score; [`timing`] times each stage of the tick.
//! The model behind the numbers is written up in `docs/force-model.md`.
//!
//! Pure computation: no threads or I/O; a tick allocates nothing. The only
//! clock read is the stage timers' (monotonic, replaceable or off, see
//! [`timing::StageClock`]).

pub mod collision;
pub mod contact;
pub mod device;
pub mod force;
pub mod metrics;
pub mod scene;
pub mod timing;
pub mod two_rate;

pub use collision::{SurfaceIndex, spheres_touch};
pub use contact::{ContactSet, DEFAULT_MIN_HOLD_TICKS, Held, HoldMode, Resolution};
pub use device::{DeviceError, DeviceSpec};
pub use force::{CouplingConfig, ForcePipeline, PipelineConfig, Stages, clamp_len};
pub use metrics::SessionMetrics;
pub use scene::{
    Fault, HapticScene, InjectedFault, MIN_TICK_ITERATIONS, SceneConfig, SceneError, StepMode,
    TickOutput,
};
pub use timing::{Stage, StageClock, StageTimer, StageTimes};
pub use two_rate::{
    ContactModel, ForceRenderer, PhysicsSide, REALTIME_PHYSICS_SOLVE, ToolSample, TwoRateScene,
};
