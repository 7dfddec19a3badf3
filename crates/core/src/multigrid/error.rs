//! Why a multigrid hierarchy or tick solver could not be built.

use thiserror::Error;

/// Why a hierarchy or a tick solver could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MgError {
    /// The options are out of range.
    #[error("multigrid options: {0}")]
    Options(&'static str),
    /// The coarsest level is too large for its dense direct solve.
    #[error(
        "the coarsest multigrid level has {unknowns} unknowns, more than the {limit} a dense solve takes; allow more levels"
    )]
    CoarseTooLarge {
        /// Unknowns of the coarsest level.
        unknowns: usize,
        /// The limit.
        limit: usize,
    },
    /// Conjugate gradients needs a symmetric operator.
    #[error("multigrid-preconditioned CG needs symmetric templates (hex), not fd")]
    NotSymmetric,
}
