//! What the tests of several parts share: a generated pendulum spec and a CSV reader.
use std::path::Path;

use anyhow::Result;

use super::{read_transitions, spec_for_domain, PlantSpec, Report};
use crate::data::{collect_random, Transition};
use crate::plant::Domain;

/// The spec `bas-train sample --domain pendulum` writes.
pub(super) fn pendulum_spec() -> String {
    let data = collect_random(Domain::Pendulum.plant().as_ref(), 5, 1);
    spec_for_domain(
        Domain::Pendulum,
        Domain::Pendulum.plant().as_ref(),
        &data,
        crate::train::FeatureSet::Thesis,
    )
    .unwrap()
}

/// Read `csv` (named `d.csv`) with [`pendulum_spec`].
pub(super) fn read(csv: &str) -> Result<(Vec<Transition>, Report)> {
    let spec = PlantSpec::parse(&pendulum_spec(), Path::new("p.toml")).unwrap();
    read_transitions(csv, Path::new("d.csv"), &spec)
}

/// The header of the CSV [`pendulum_spec`] describes.
pub(super) const HEADER: &str = "theta,theta_dot,force,reward,next_theta,next_theta_dot,terminal";

/// The error, with its context, of parsing `text` as `p.toml`, which must fail.
pub(super) fn spec_error(text: &str) -> String {
    format!(
        "{:#}",
        PlantSpec::parse(text, Path::new("p.toml")).unwrap_err()
    )
}
