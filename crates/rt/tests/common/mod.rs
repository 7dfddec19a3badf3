//! Builders the runtime's tests share.
#![allow(dead_code)]

use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};

/// A 4 x 4 x 2 cm block of liver tissue at h = 5 mm, bottom fixed, under
/// a 1 cm tool, and the tool centre at first contact over the top centre.
pub fn pressed_block() -> (HapticScene<f32>, [f64; 3]) {
    let grid = Grid::new_box([0.0; 3], 0.005, [8, 8, 4], Material::liver()).unwrap();
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
    for n in cnn.cells_in(&Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, 1e-9],
    }) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    let scene = HapticScene::new(cnn, SceneConfig::new(0.01)).unwrap();
    let top = [0.02, 0.02, 0.02 + scene.contact_radius_m()];
    (scene, top)
}
