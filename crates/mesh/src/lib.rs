//! Mesh side of hapticell (work in progress).
