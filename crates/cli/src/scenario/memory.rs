//! The up-front memory check of a model's lattice against this machine.
//!
//! The engine refuses a grid beyond its fixed size limit
//! (`hapticell_core::grid::MAX_LATTICE_NODES`, about 21 GB of state), which
//! is a limit of the engine, not of the machine. Before a mesh is voxelized
//! or a box domain is built, the command line also compares the lattice's
//! estimated state (`STATE_BYTES_PER_NODE_F32` per lattice node) with the
//! memory this machine has available (`MemAvailable` of `/proc/meminfo`), and
//! refuses a spacing that would not fit, with the estimate, instead of
//! running the machine out of memory half-way through a build.

use hapticell_core::grid::STATE_BYTES_PER_NODE_F32;

/// Lattice nodes of a grid of `cubes` cubes: `prod(cubes + 1)`.
pub fn lattice_nodes(cubes: [usize; 3]) -> u128 {
    cubes.iter().map(|&c| c as u128 + 1).product()
}

/// Lattice nodes of the grid that covers a box of `extent_m` (m) at
/// `spacing_m` (m), with the voxelizer's margin of a few cubes per side.
pub fn lattice_nodes_for_extent(extent_m: [f64; 3], spacing_m: f64) -> u128 {
    const MARGIN_CUBES: f64 = 4.0;
    extent_m
        .iter()
        .map(|&e| {
            let c = (e / spacing_m).ceil().max(1.0) + MARGIN_CUBES;
            if c.is_finite() && c < 1e12 {
                c as u128 + 1
            } else {
                u128::MAX >> 64
            }
        })
        .fold(1u128, |a, c| a.saturating_mul(c))
}

/// Estimated state of `nodes` lattice nodes, in bytes.
pub fn state_bytes(nodes: u128) -> u128 {
    nodes.saturating_mul(STATE_BYTES_PER_NODE_F32 as u128)
}

/// Environment variable that caps the memory a model may use, in MB
/// (overrides `MemAvailable`; to keep a shared machine responsive, and for
/// tests).
pub const MEMORY_LIMIT_ENV: &str = "HAPTICELL_MEMORY_LIMIT_MB";

/// Bytes of memory available on this machine (`MemAvailable`, or
/// [`MEMORY_LIMIT_ENV`] when set), if known; a cap that is not a whole
/// number of MB is an error, not ignored.
pub fn available_bytes() -> Result<Option<u128>, String> {
    if let Ok(v) = std::env::var(MEMORY_LIMIT_ENV) {
        return match v.trim().parse::<u128>() {
            Ok(mb) if mb > 0 => Ok(Some(mb.saturating_mul(1_000_000))),
            _ => Err(format!(
                "{MEMORY_LIMIT_ENV}={v:?}: expected a positive whole number of MB"
            )),
        };
    }
    Ok(std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| parse_mem_available(&t)))
}

/// Peak memory of `simulate` beyond its fixed part, per lattice node
/// (bytes): the f64 network and its copies (the engine's, the haptic
/// scene's), the solver's vectors and the recorded series. Measured as the
/// peak resident size of box scenarios at several sizes
/// (`tests/simulate_errors.rs::the_memory_estimate_follows_the_peak_resident_size`).
pub const RUN_BYTES_PER_LATTICE_NODE: u128 = 380;
/// More per node when VTK files are written (bytes): the ASCII text of a
/// frame (positions, displacement, strain, stress) is built in memory.
pub const VTK_BYTES_PER_NODE: u128 = 1150;
/// The run's fixed part (bytes): the binary, its libraries, the fonts.
pub const RUN_BASE_BYTES: u128 = 8_000_000;

/// Estimated peak memory of a `simulate` run on a network of
/// `lattice_nodes` lattice nodes and `cells` cells (bytes).
pub fn run_bytes(lattice_nodes: u128, cells: u128, vtk: bool) -> u128 {
    RUN_BASE_BYTES
        + lattice_nodes.saturating_mul(RUN_BYTES_PER_LATTICE_NODE)
        + if vtk {
            cells.saturating_mul(VTK_BYTES_PER_NODE)
        } else {
            0
        }
}

/// `MemAvailable` (bytes) from the text of `/proc/meminfo`.
pub fn parse_mem_available(meminfo: &str) -> Option<u128> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u128 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// `Err` with a one-line reason when `nodes` lattice nodes need more memory
/// than `available` bytes (`None`: unknown, accepted).
pub fn check_fits(nodes: u128, spacing_m: f64, available: Option<u128>) -> Result<(), String> {
    let need = state_bytes(nodes);
    match available {
        Some(avail) if need > avail => Err(format!(
            "spacing {spacing_m} m needs {nodes} lattice nodes, about {} MB of state, more than the {} MB of memory available on this machine (or {MEMORY_LIMIT_ENV}); use a larger spacing",
            need / 1_000_000,
            avail / 1_000_000
        )),
        _ => Ok(()),
    }
}

/// [`check_fits`] against this machine's available memory.
pub fn check_fits_machine(nodes: u128, spacing_m: f64) -> Result<(), String> {
    check_fits(nodes, spacing_m, available_bytes()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_mem_available() {
        let t = "MemTotal:       24000000 kB\nMemFree:  1 kB\nMemAvailable:   2000 kB\n";
        assert_eq!(parse_mem_available(t), Some(2000 * 1024));
        assert_eq!(parse_mem_available("MemTotal: 5 kB\n"), None);
        assert_eq!(parse_mem_available("MemAvailable: lots\n"), None);
    }

    #[test]
    fn refuses_what_does_not_fit_with_the_estimate() {
        let nodes = lattice_nodes([99, 99, 99]); // 1e6 nodes, 160 MB
        assert_eq!(nodes, 1_000_000);
        assert!(check_fits(nodes, 0.001, Some(1_000_000_000)).is_ok());
        let e = check_fits(nodes, 0.001, Some(100_000_000)).unwrap_err();
        assert!(e.contains("160 MB"), "{e}");
        assert!(e.contains("100 MB"), "{e}");
        assert!(check_fits(nodes, 0.001, None).is_ok());
    }

    #[test]
    fn extent_estimate_covers_the_grid_and_never_overflows() {
        let n = lattice_nodes_for_extent([0.1, 0.1, 0.1], 0.01);
        assert!(n >= 11 * 11 * 11, "{n}");
        let huge = lattice_nodes_for_extent([1.0, 1.0, 1.0], 1e-12);
        assert!(check_fits(huge, 1e-12, Some(u64::MAX as u128)).is_err());
    }
}
