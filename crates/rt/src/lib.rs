//! Real-time runtime of hapticell (work in progress).
