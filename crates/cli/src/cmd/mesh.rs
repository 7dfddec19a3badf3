//! `hapticell mesh`: the offline mesher. A tetrahedral volume mesh or a
//! closed surface mesh in, the cubic-cell model out (see docs/mesher.md).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use crate::scenario::extent;
use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use hapticell_mesh::{
    BoundaryRule, ClosedSurface, Mesh, TetRule, Units, VoxelModel, VoxelizeOptions, read_path,
    save_model, voxelize_mesh_with_progress, write_vtu,
};

/// How a cube is kept for a tetrahedral mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RuleArg {
    /// Its centre lies in a tet (default).
    Center,
    /// The share of it covered by tets is at least --fraction.
    Fraction,
}

/// How a cube that the surface passes through is kept for a surface mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BoundaryArg {
    /// Its centre is inside the surface (default).
    Center,
    /// Always (a conservative cover).
    All,
}

/// Options of `hapticell mesh`.
#[derive(Debug, Args)]
pub struct MeshArgs {
    /// The mesh: Gmsh .msh (v1, 2.x, 4.1), legacy VTK .vtk, .obj or .stl;
    /// tetrahedra or a closed triangle surface.
    pub input: PathBuf,
    /// Cube edge h, in metres (whatever --units says about the file).
    #[arg(long, value_name = "H", allow_hyphen_values = true)]
    pub spacing: f64,
    /// Save the model here (refuses to overwrite an existing file without --force).
    #[arg(long, value_name = "MODEL")]
    pub out: Option<PathBuf>,
    /// Write the cube model for ParaView (.vtu).
    #[arg(long, value_name = "FILE.vtu")]
    pub vtk: Option<PathBuf>,
    /// Length unit of the file's coordinates: m, cm or mm.
    #[arg(long, value_name = "U", default_value = "m", value_parser = parse_units)]
    pub units: Units,
    /// Print exactly one JSON object on standard output:
    /// {"cells", "nodes", "model_volume", "input_volume", "spacing"}.
    #[arg(long)]
    pub json: bool,
    /// Overwrite an existing --out file.
    #[arg(long)]
    pub force: bool,
    /// Rule for tetrahedral meshes.
    #[arg(long, value_enum, default_value_t = RuleArg::Center)]
    pub rule: RuleArg,
    /// With --rule fraction: the covered share (0 to 1) a cube needs.
    #[arg(long, default_value_t = 0.5, value_name = "F")]
    pub fraction: f64,
    /// With --rule fraction: sample points per axis and cube (1 to 16).
    #[arg(long, default_value_t = 4, value_name = "N")]
    pub samples: u32,
    /// Rule for the cubes a surface mesh passes through.
    #[arg(long, value_enum, default_value_t = BoundaryArg::Center)]
    pub boundary: BoundaryArg,
    /// Keep groups of cubes that are not face-connected to the main body.
    #[arg(long)]
    pub keep_islands: bool,
    /// Embed this graphical surface instead of the input's own surface
    /// (same --units).
    #[arg(long, value_name = "FILE")]
    pub surface: Option<PathBuf>,
    /// Give the cubes whose centre lies inside this closed mesh material
    /// id 1 (e.g. a tumour; same --units).
    #[arg(long, value_name = "FILE")]
    pub region: Option<PathBuf>,
}

fn parse_units(s: &str) -> Result<Units, String> {
    Units::parse(s).ok_or_else(|| format!("unknown unit `{s}` (use m, cm or mm)"))
}

fn refuse_existing(path: &Path, force: bool) -> anyhow::Result<()> {
    if path.exists() && !force {
        bail!(
            "{} already exists; pass --force to overwrite it",
            path.display()
        );
    }
    Ok(())
}

/// Runs `hapticell mesh`: read the mesh, voxelize it, embed the surface,
/// assign the region's material, write the model, report.
pub fn run(args: MeshArgs) -> anyhow::Result<()> {
    if !(args.spacing.is_finite() && args.spacing > 0.0) {
        bail!(
            "--spacing {} must be a positive number of metres",
            args.spacing
        );
    }
    if let Some(out) = &args.out {
        refuse_existing(out, args.force)?;
    }
    let mesh = read_path(&args.input, args.units)?;
    let extent_m = mesh.bbox().map(|b| b.extent());
    if let Some(e) = extent_m {
        // What the user is about to voxelize, before it takes time or
        // memory: its size in the file's units and in metres (on a
        // terminal at once; always in the report).
        if std::io::stderr().is_terminal() && !args.json {
            eprintln!("extent:       {}", extent::describe(e, args.units));
        }
        if let Some(w) = extent::units_warning(e, args.units) {
            eprintln!("warning: {w}");
        }
        extent::check_fits(e, args.spacing, args.units).map_err(anyhow::Error::msg)?;
    }
    let mut model = voxelize(&mesh, &args)?;
    let region_cubes = embed_and_assign(&mut model, &mesh, &args)?;
    if let Some(out) = &args.out {
        // Checked again: the file may have appeared while we worked.
        refuse_existing(out, args.force)?;
        save_model(out, &model)?;
    }
    if let Some(vtk) = &args.vtk {
        write_vtu(vtk, &model)?;
    }
    notes(&model, &mesh);
    let (cells, nodes) = (model.active_count(), model.cell_count());
    if args.json {
        let v = serde_json::json!({
            "cells": cells,
            "nodes": nodes,
            "model_volume": model.model_volume_m3(),
            "input_volume": model.input_volume_m3,
            "spacing": model.spacing_m,
            "extent_m": extent_m,
            "units": args.units.name(),
        });
        println!("{v}");
        return Ok(());
    }
    report(&args, &mesh, &model, extent_m, region_cubes);
    Ok(())
}

/// The voxelizer's options from the command line.
fn voxel_options(args: &MeshArgs) -> VoxelizeOptions {
    VoxelizeOptions {
        tet_rule: match args.rule {
            RuleArg::Center => TetRule::CenterInTet,
            RuleArg::Fraction => TetRule::VolumeFraction {
                threshold: args.fraction,
                samples: args.samples,
            },
        },
        boundary_rule: match args.boundary {
            BoundaryArg::Center => BoundaryRule::CenterInside,
            BoundaryArg::All => BoundaryRule::AllTouched,
        },
        keep_islands: args.keep_islands,
    }
}

/// Voxelizes `mesh` with a progress bar on standard error.
fn voxelize(mesh: &Mesh, args: &MeshArgs) -> anyhow::Result<VoxelModel> {
    let opts = voxel_options(args);
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(1000),
        indicatif::ProgressDrawTarget::stderr(),
    );
    bar.set_style(
        indicatif::ProgressStyle::with_template("voxelizing {bar:40} {percent}% {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let model = voxelize_mesh_with_progress(mesh, args.spacing, &opts, &mut |f| {
        bar.set_position((f.clamp(0.0, 1.0) * 1000.0) as u64)
    })
    .with_context(|| format!("voxelizing {}", args.input.display()))?;
    bar.finish_and_clear();
    Ok(model)
}

/// Embeds the drawn surface (`--surface`, or the mesh's own) and gives the
/// `--region`'s cubes material 1; returns how many there were.
fn embed_and_assign(
    model: &mut VoxelModel,
    mesh: &Mesh,
    args: &MeshArgs,
) -> anyhow::Result<Option<usize>> {
    let surface = match &args.surface {
        Some(p) => match read_path(p, args.units)? {
            Mesh::Surface(s) => s,
            Mesh::Tet(t) => t.boundary_surface(),
        },
        None => mesh.surface(),
    };
    model.embed_surface(&surface).with_context(|| {
        format!(
            "embedding the surface of {}",
            args.surface.as_ref().unwrap_or(&args.input).display()
        )
    })?;
    let mut region_cubes = None;
    if let Some(p) = &args.region {
        let s = ClosedSurface::from_path(p, args.units)?;
        let n = model.assign_material(&hapticell_mesh::MaterialRegion::Surface(s), 1);
        if n == 0 {
            bail!(
                "region {} contains no cube centre of the model",
                p.display()
            );
        }
        region_cubes = Some(n);
    }
    Ok(region_cubes)
}

/// Warnings about the model: its volume against the input's, islands.
fn notes(model: &VoxelModel, mesh: &Mesh) {
    let volume = extent::volume_warning(
        model.model_volume_m3(),
        model.input_volume_m3,
        mesh.surface().area(),
        model.spacing_m,
    );
    if let Some(w) = &volume {
        eprintln!("warning: {w}");
    }
    if model.islands.islands > 0 {
        eprintln!(
            "note: {} island(s) of {} cube(s) not face-connected to the main body were {}",
            model.islands.islands,
            model.islands.island_cubes,
            if model.islands.dropped {
                "dropped (keep them with --keep-islands)"
            } else {
                "kept"
            }
        );
    }
}

/// The report on standard output.
fn report(
    args: &MeshArgs,
    mesh: &Mesh,
    model: &VoxelModel,
    extent_m: Option<[f64; 3]>,
    region_cubes: Option<usize>,
) {
    let (cells, nodes) = (model.active_count(), model.cell_count());
    let (nverts, nelems) = match mesh {
        Mesh::Tet(t) => (t.positions.len(), t.tets.len()),
        Mesh::Surface(s) => (s.positions.len(), s.triangles.len()),
    };
    let c = model.cubes;
    println!(
        "input:        {} ({} mesh, {} vertices, {} {}; units {})",
        args.input.display(),
        mesh.kind(),
        nverts,
        nelems,
        if matches!(mesh, Mesh::Tet(_)) {
            "tets"
        } else {
            "triangles"
        },
        args.units
    );
    if let Some(e) = extent_m {
        println!("extent:       {}", extent::describe(e, args.units));
    }
    println!(
        "grid:         {} x {} x {} cubes of {} m, origin ({:.6}, {:.6}, {:.6}) m",
        c[0], c[1], c[2], model.spacing_m, model.origin_m[0], model.origin_m[1], model.origin_m[2]
    );
    println!("cells:        {cells} active cubes");
    println!("nodes:        {nodes} CNN cells (nodes of active cubes)");
    let rel = if model.input_volume_m3 > 0.0 {
        format!(
            " ({:+.2}%)",
            100.0 * (model.model_volume_m3() / model.input_volume_m3 - 1.0)
        )
    } else {
        String::new()
    };
    println!("model volume: {:.6e} m^3{rel}", model.model_volume_m3());
    println!("input volume: {:.6e} m^3", model.input_volume_m3);
    if let Some(e) = &model.embedding {
        println!("surface:      {} vertices embedded", e.vertex_count());
    }
    if let Some(n) = region_cubes {
        println!("region:       {n} cubes given material 1");
    }
    if let Some(out) = &args.out {
        println!("wrote:        {}", out.display());
    }
    if let Some(vtk) = &args.vtk {
        println!("wrote:        {}", vtk.display());
    }
}
