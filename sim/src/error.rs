//! The one error type of the simulator crate.

/// Everything the simulator can reject. Each variant names the offending field so a user can fix it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A gene is NaN or infinite.
    #[error("gene {gene} is not a finite number ({value})")]
    GeneNotFinite {
        /// The gene's name, as in [`crate::GENE_NAMES`].
        gene: &'static str,
        /// The value that was given.
        value: f64,
    },
    /// A gene lies outside its Table I bounds.
    #[error("gene {gene} = {value} is outside its bounds [{min}, {max}]")]
    GeneOutOfRange {
        /// The gene's name.
        gene: &'static str,
        /// The value that was given.
        value: f64,
        /// The lower bound.
        min: f64,
        /// The upper bound.
        max: f64,
    },
    /// The look-ahead genes violate `l_min <= l_b <= l_max`.
    #[error("look-ahead genes must satisfy l_min <= l_b <= l_max, got l_min = {l_min}, l_b = {l_b}, l_max = {l_max}")]
    LookaheadOrder {
        /// Minimum look-ahead.
        l_min: f64,
        /// Nominal look-ahead.
        l_b: f64,
        /// Maximum look-ahead.
        l_max: f64,
    },
    /// A genome was built from the wrong number of genes.
    #[error("a genome has {expected} genes, got {got}")]
    GeneCount {
        /// Always nine.
        expected: usize,
        /// What was given.
        got: usize,
    },
    /// A scenario field is invalid.
    #[error("scenario field {field} is invalid: {reason}")]
    InvalidScenario {
        /// Dotted path of the field, e.g. `rates.control_hz`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A path cannot be built from the given specification.
    #[error("invalid path: {0}")]
    InvalidPath(String),
    /// No preset has this name.
    #[error("unknown scenario preset {name:?}; known presets: {known}")]
    UnknownPreset {
        /// The name asked for.
        name: String,
        /// The names that exist, comma separated.
        known: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, SimError>;

/// Builds an [`SimError::InvalidScenario`].
pub(crate) fn invalid(field: &str, reason: impl Into<String>) -> SimError {
    SimError::InvalidScenario { field: field.to_owned(), reason: reason.into() }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn positive(field: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be a finite number > 0, got {value}")))
    }
}

/// Checks that `value` is finite and at least zero.
pub(crate) fn non_negative(field: &str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be a finite number >= 0, got {value}")))
    }
}

/// Checks that `low <= high` for a range given as two fields.
pub(crate) fn ordered(field: &str, low: f64, high: f64) -> Result<()> {
    if low <= high { Ok(()) } else { Err(invalid(field, format!("range is inverted: {low} > {high}"))) }
}
