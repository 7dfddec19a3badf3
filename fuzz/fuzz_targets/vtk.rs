//! Fuzz target: the Vtk reader, then the voxelizer and the model file.
#![no_main]

use hapticell_mesh::read::Format;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    hapticell_fuzz::mesh(data, Format::Vtk);
});
