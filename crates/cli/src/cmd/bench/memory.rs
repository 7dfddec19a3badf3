//! The memory case: the peak resident memory of building and stepping a
//! large phantom, in a child process of its own so that no other case
//! inflates it.

use std::process::Command;

use anyhow::{Context, Result, bail};
use hapticell_core::{Cnn, CnnParams, Components, Material, Method, NodeId, SolveOptions};
use serde::{Deserialize, Serialize};

use super::machine::{status_mb, vm_hwm_mb};
use super::models::{apply_step_load, phantom_spacing_for};
use super::progress;

/// The memory child's report: the model and the process's peak resident
/// memory after each phase of building and stepping it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MemoryReport {
    /// Which model.
    pub model: String,
    /// Cells of the model.
    pub nodes: usize,
    /// Padded lattice nodes.
    pub lattice_nodes: usize,
    /// Phantom spacing (m).
    pub spacing_m: f64,
    /// Distinct templates.
    pub templates: usize,
    /// Peak resident memory at the end (MB).
    pub vm_hwm_mb: Option<f64>,
    /// `vm_hwm_mb` per node (bytes).
    pub bytes_per_node: Option<f64>,
    /// The peak and resident memory after each phase.
    pub phases: Vec<Phase>,
}

/// The memory after one phase of the child.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Phase {
    /// `start`, `calibrated`, `voxelized`, `grid`, `network`, `stepped`.
    pub phase: String,
    /// Peak resident memory so far (MB).
    pub vm_hwm_mb: Option<f64>,
    /// Resident memory now (MB).
    pub vm_rss_mb: Option<f64>,
}

/// The memory case: the child run on a model of about `nodes` nodes, its
/// report read back.
pub fn memory_case(nodes: usize) -> Result<MemoryReport> {
    let exe = std::env::current_exe().context("cannot find the hapticell executable")?;
    let out = Command::new(&exe)
        .args([
            "bench",
            "--memory-child",
            "--memory-nodes",
            &nodes.to_string(),
        ])
        .output()
        .with_context(|| format!("cannot run {}", exe.display()))?;
    if !out.status.success() {
        bail!(
            "the memory child failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let v: MemoryReport =
        serde_json::from_slice(&out.stdout).context("the memory child's report")?;
    progress(&format!(
        "memory: {} nodes, peak resident {:.1} MB",
        v.nodes,
        v.vm_hwm_mb.unwrap_or(f64::NAN)
    ));
    Ok(v)
}

/// The memory child: builds the phantom of about `nodes` nodes in f32,
/// steps it, prints `{"nodes", "vm_hwm_mb", "phases": [...]}`.
pub fn memory_child(nodes: usize) -> Result<()> {
    let mut phases = Vec::new();
    let mut mark = |name: &str| {
        phases.push(Phase {
            phase: name.into(),
            vm_hwm_mb: vm_hwm_mb(),
            vm_rss_mb: status_mb("VmRSS:"),
        });
    };
    mark("start");
    let h = phantom_spacing_for(nodes)?;
    mark("calibrated");
    let model = hapticell_mesh::phantom::try_liver(h)
        .map_err(|e| anyhow::anyhow!("liver phantom at spacing {h} m: {e}"))?;
    mark("voxelized");
    let grid = model
        .to_grid(vec![Material::liver()])
        .context("liver phantom grid")?;
    drop(model);
    mark("grid");
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).context("liver network")?;
    mark("network");
    let z_min = cnn
        .cells()
        .map(|n| cnn.position(n)[2])
        .fold(f64::INFINITY, f64::min);
    let base: Vec<NodeId> = cnn
        .cells()
        .filter(|&n| cnn.position(n)[2] <= z_min + 0.5 * h)
        .collect();
    for n in base {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    apply_step_load(&mut cnn)?;
    let opts = SolveOptions {
        tolerance: 0.0,
        max_iterations: 5,
        method: Method::Cg,
    };
    for _ in 0..3 {
        cnn.step(1e-3, &opts);
    }
    mark("stepped");
    let lattice = cnn.lattice().len();
    let cells = cnn.cell_count();
    let v = MemoryReport {
        model: "built-in phantom, f32".into(),
        nodes: cells,
        lattice_nodes: lattice,
        spacing_m: h,
        templates: cnn.templates().keys.len(),
        vm_hwm_mb: vm_hwm_mb(),
        bytes_per_node: vm_hwm_mb().map(|m| m * 1024.0 * 1024.0 / cells as f64),
        phases,
    };
    println!("{}", serde_json::to_string(&v)?);
    Ok(())
}
