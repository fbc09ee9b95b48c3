//! The model online LSPI returns with the project's map: that map fitted by BAS-FQI to
//! everything the online learner gathered while it explored with the thesis's map.
use anyhow::Result;

use crate::data::Transition;
use crate::learn::Learned;
use crate::model::Model;
use crate::plant::Domain;
use crate::train::{fit, full_features_without_validation, Method, TrainConfig};

/// The project's map fitted by BAS-FQI to every transition the online learner gathered
/// (`data`, mirror images included; its first `warm_len` the random stretch, whose states
/// fit the map as they fit the exploring one), or `None` where the project's map is the
/// thesis's (the bicycle's): the online learner's own controller is then the model.
/// `online` is that controller's model, whose provenance the fitted one keeps.
///
/// Why not the online learner's LSTD on the project's map: measured on the pendulum (seeds
/// 1–5, 10,000 steps, fixed point, 20 test episodes), online LSPI with the narrow map
/// explores with chattering controllers (2,185–2,242, 43–46 N a step), and batch LSPI on the
/// transitions the thesis map's online learner gathered fell at once on three seeds of four
/// (2,495 on the fourth), its map fitted to the random stretch or to all of them; BAS-FQI,
/// stopped early as in batch training, earned 2,942–2,944 on the same transitions, and
/// 2,937 on the narrow map's own. The map is [`full_features_without_validation`]
/// (validation episodes would be plant steps beyond the budget): the pendulum's takes the
/// widest of [`crate::train::PENDULUM_ACTION_WIDTHS`], the one FQI did best with on every
/// seed (validation means on those transitions: n_u = 50 2,809–2,889, 56 2,923–2,943, 62.5
/// 2,936–2,943).
pub(super) fn fit_project_map(
    domain: Domain,
    online: &Model,
    data: &[Transition],
    warm_len: usize,
    cfg: &TrainConfig,
) -> Result<Option<(Model, Learned)>> {
    let map = full_features_without_validation(domain, &data[..warm_len.min(data.len())], cfg)?;
    if map == online.features {
        return Ok(None);
    }
    let fqi = TrainConfig {
        method: Method::BasFqi,
        ..cfg.clone()
    };
    let sk = Model {
        features: map,
        weights: Vec::new(),
        ..online.clone()
    };
    // `online` was learned from the same transitions: its calibration states are kept.
    let (mut model, learned, samples) = fit(sk, data, &fqi, |_| {})?;
    let p = &mut model.provenance;
    p.samples = samples;
    p.options.push(format!(
        "map=the project's, fitted by bas-fqi to every transition ({} iterations{}); explored with the thesis's map ({} improvements)",
        learned.iterations,
        if learned.converged { ", converged" } else { "" },
        online.provenance.iterations,
    ));
    if learned.ridge_used > 0.0 {
        p.options.push(format!("ridge={:e}", learned.ridge_used));
    }
    Ok(Some((model, learned)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{collect_random, with_mirror_images};
    use crate::model::{FeatureSpec, Provenance};
    use crate::train::{full_features, skeleton, thesis_features, FeatureSet};

    /// The exploring learner's model (the thesis's map, no weights) and the full-map
    /// configuration, on `episodes` random episodes of `domain` with their mirror images.
    fn setup(domain: Domain, episodes: usize) -> (Model, Vec<Transition>, TrainConfig) {
        let plant = domain.plant();
        let data = collect_random(plant.as_ref(), episodes, 3);
        let data = with_mirror_images(plant.as_ref(), data).unwrap_or_else(|d| d);
        let explore = TrainConfig::thesis(domain, Method::OnlineLspi);
        let online = skeleton(
            plant.state_names(),
            plant.action_variables(),
            plant.schedule(),
            plant.gamma(),
            thesis_features(domain, &data, &explore).unwrap(),
            Provenance::default(),
        );
        let mut cfg = explore;
        cfg.features = FeatureSet::Full;
        (online, data, cfg)
    }

    /// Where the project's map is the thesis's (the bicycle's), there is nothing to fit: the
    /// online controller is the model.
    #[test]
    fn the_bicycle_keeps_the_online_controller() {
        let (online, data, cfg) = setup(Domain::Bicycle, 5);
        let n = data.len();
        assert!(fit_project_map(Domain::Bicycle, &online, &data, n, &cfg)
            .unwrap()
            .is_none());
    }

    /// The pendulum's model is the project's map at the widest action width, fitted by
    /// FQI to every transition, its map fitted to the first `warm_len` only.
    #[test]
    fn the_pendulum_gets_the_project_map_by_fqi() {
        let (online, data, mut cfg) = setup(Domain::Pendulum, 60);
        cfg.kernel = bas_embedded::Kernel::Gaussian;
        let warm = data.len() / 2;
        let (model, learned) = fit_project_map(Domain::Pendulum, &online, &data, warm, &cfg)
            .unwrap()
            .expect("the pendulum's project map differs from the thesis's");
        let expected = {
            let mut m = full_features(Domain::Pendulum, &data[..warm], &cfg).unwrap();
            if let FeatureSpec::Rbf { action_norm, .. } = &mut m {
                *action_norm = vec![62.5];
            }
            m
        };
        assert_eq!(model.features, expected);
        assert_eq!(model.weights.len(), 57);
        assert_eq!(learned.weights, model.weights);
        assert_eq!(model.provenance.samples, data.len() * 8);
        assert!(model
            .provenance
            .options
            .iter()
            .any(|o| o.starts_with("map=the project's, fitted by bas-fqi")));
    }
}
