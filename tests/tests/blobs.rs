//! Real exported blobs under attack: every bit flip and truncation of a bicycle blob, the
//! same seed giving the same bicycle blob, and a short mutational fuzz run of the loader
//! over real pendulum, bicycle and double-integrator blobs (the long run is `fuzz/`).
use std::sync::OnceLock;

use bas_e2e::corrupt::assert_every_corruption_refused;
use bas_e2e::fuzz::{blob_case, Mutator, Stats};
use bas_embedded::blob::{FORMAT_VERSION, OLDEST_FORMAT_VERSION};
use bas_embedded::{AnyPolicy, BicyclePolicy, Error, Kernel, PendulumPolicy};
use bas_train::export::export;
use bas_train::plant::Domain;
use bas_train::train::{train_domain, FeatureSet, Method, TrainConfig};

fn train_blob(domain: Domain, episodes: usize, seed: u64) -> Vec<u8> {
    train_blob_with(domain, episodes, seed, Kernel::Thesis)
}

fn train_blob_with(domain: Domain, episodes: usize, seed: u64, kernel: Kernel) -> Vec<u8> {
    let plant = domain.plant();
    let mut cfg = TrainConfig::thesis(domain, Method::BasLspi);
    cfg.kernel = kernel;
    let model = train_domain(domain, plant.as_ref(), episodes, seed, &cfg, vec![], |_| {}).unwrap();
    export(&model).unwrap().0
}

/// Real blobs of the three plants, trained once.
fn blobs() -> &'static [(Domain, Vec<u8>)] {
    static CELL: OnceLock<Vec<(Domain, Vec<u8>)>> = OnceLock::new();
    CELL.get_or_init(|| {
        vec![
            (Domain::Pendulum, train_blob(Domain::Pendulum, 300, 1)),
            (Domain::Bicycle, train_blob(Domain::Bicycle, 200, 1)),
            (
                Domain::DoubleIntegrator,
                train_blob(Domain::DoubleIntegrator, 300, 1),
            ),
            // The Gaussian kernel's blob carries a trailer of tables.
            (
                Domain::Pendulum,
                train_blob_with(Domain::Pendulum, 300, 1, Kernel::Gaussian),
            ),
        ]
    })
}

fn bicycle() -> &'static [u8] {
    &blobs()[1].1
}

#[test]
fn the_bicycle_blob_loads_in_its_build_and_is_refused_by_the_pendulum_build() {
    let b = bicycle();
    let p = BicyclePolicy::from_blob(b).unwrap();
    assert_eq!((p.state_len(), p.action().dims.len()), (4, 2));
    assert_eq!(
        PendulumPolicy::from_blob(b),
        Err(Error::Capacity {
            what: "state variables",
            needed: 4,
            capacity: 2
        })
    );
}

/// Every single-bit flip and truncation of every real blob (pendulum, bicycle, double
/// integrator, and the Gaussian pendulum's, whose trailer of tables is 4 KB) is refused by
/// the check that must catch it: a flip in the payload, the trailer, the counts or the CRC by
/// the CRC, in a length field or a truncation by the length check.
#[test]
fn every_flip_and_truncation_of_a_real_blob_is_refused_by_its_check() {
    for (domain, b) in blobs() {
        let trailer = u16::from_le_bytes([b[10], b[11]]);
        eprintln!(
            "{domain:?} blob: {} bytes, trailer {trailer} bytes",
            b.len()
        );
        walk(b);
    }
}

/// Every flip and truncation of `b`, refused by the check that must catch it, in both the
/// bicycle's build and the widest one.
fn walk(b: &[u8]) {
    let by_bicycle =
        assert_every_corruption_refused(b, |c| BicyclePolicy::from_blob(c).map(|_| ()));
    let by_any = assert_every_corruption_refused(b, |c| AnyPolicy::from_blob(c).map(|_| ()));
    assert_eq!(by_bicycle, by_any);
    eprintln!("refused by magic, version, length, CRC: {by_any:?}");
    // Every flip past the header's first six bytes that is not in a length is the CRC's,
    // and so is a version flip onto another readable version (3 → 2, 3 → 1).
    let readable = (0..16)
        .map(|bit| u16::from_le_bytes([b[4], b[5]]) ^ (1 << bit))
        .filter(|v| (OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(v))
        .count();
    assert_eq!(by_any[3], 8 * (b.len() - 6 - 6) + readable);
    assert_eq!(by_any[1], 16 - readable);
}

#[test]
fn the_same_seed_gives_the_same_bicycle_blob() {
    assert_eq!(train_blob(Domain::Bicycle, 200, 1), bicycle());
    assert_ne!(train_blob(Domain::Bicycle, 200, 2), bicycle());
}

/// 10^5 mutated real blobs (bit flips, byte sets, inserts, deletes, truncations, splices;
/// three quarters with length and CRC rewritten so the decoder sees them): nothing panics,
/// whatever loads validates, re-encodes to itself and decides in range, and tables
/// that load decide in range through the fast path.
#[test]
fn short_fuzz_run_of_the_loader() {
    let seeds: Vec<Vec<u8>> = blobs().iter().map(|(_, b)| b.clone()).collect();
    for s in &seeds {
        let mut case = vec![0u8];
        case.extend(s);
        let st = blob_case(&case);
        assert!(st.loaded >= 1, "a real blob must load: {st:?}");
    }
    let mut m = Mutator::new(1);
    let mut total = Stats::default();
    let n = 100_000;
    let t0 = std::time::Instant::now();
    for _ in 0..n {
        total.add(blob_case(&m.case(&seeds)));
    }
    eprintln!(
        "{n} cases in {:.1} s: {} loads refused, {} accepted, {} decisions, {} slow exhaustive, \
         {} tables accepted",
        t0.elapsed().as_secs_f64(),
        total.refused,
        total.loaded,
        total.decisions,
        total.slow,
        total.lattices
    );
    // The sealed cases reach the decoder: some mutants load (and were checked), some with
    // their tables (decided through them).
    assert!(total.loaded > 100, "{total:?}");
    assert!(total.lattices > 10, "{total:?}");
    assert!(total.refused > total.loaded, "{total:?}");
}

/// What a firmware's build script reads from each real blob: its sizes, its decision path and
/// the features that path and its kernel need, and the source that embeds it.
#[test]
fn a_firmware_build_reads_each_real_blob() {
    use bas_embedded::embed::Embedding;
    use bas_embedded::DecisionPath;
    let want = [
        (
            2,
            1,
            DecisionPath::General,
            ["general-search", "kernel-thesis"],
        ),
        (
            4,
            2,
            DecisionPath::General,
            ["general-search", "kernel-thesis"],
        ),
        (2, 1, DecisionPath::General, ["general-search", "poly"]),
        (
            2,
            1,
            DecisionPath::NodeTables,
            ["kernel-gaussian", "kernel-gaussian"],
        ),
    ];
    for ((domain, b), (s, d, path, features)) in blobs().iter().zip(want) {
        let e = Embedding::of(b).unwrap();
        assert_eq!(
            (e.state_len, e.dims, e.path, e.features),
            (s, d, path, features),
            "{domain:?}"
        );
        assert_eq!(e.len, b.len());
        assert_eq!(e.missing_feature(|f| features.contains(&f)), None);
        assert_eq!(e.missing_feature(|_| false), Some(features[0]));
        let src = e.source("Fw", "p.bas").to_string();
        assert!(
            src.contains(&format!("pub const STATE_LEN: usize = {s};")),
            "{src}"
        );
        assert!(
            src.contains(&format!("pub const WEIGHTS: usize = {};", e.weights)),
            "{src}"
        );
        assert!(
            src.contains(&format!("Aligned<[u8; {}]>", b.len())),
            "{src}"
        );
        assert!(!e.f32 && src.contains("WEIGHTS>;"), "{src}");
        // In f32 (the firmware's `arith-f32`): the general search whatever the tables, and
        // the controller type in f32.
        let f = e.in_f32();
        assert_eq!(
            (f.path, f.features),
            (DecisionPath::General, ["general-search", features[1]]),
            "{domain:?}"
        );
        let src = f.source("Fw", "p.bas").to_string();
        assert!(src.contains("WEIGHTS, bas_embedded::F32>;"), "{src}");
    }
    assert!(Embedding::of(b"not a blob").is_err());
}

/// The pendulum's `--features full` map under either kernel exports a blob the loader takes.
/// Its readings saturate 8 units out, which with the thesis kernel (unit σ², σ = 0.35) was 65
/// kernel units, beyond the firmware's ±64: `train --features full --kernel thesis` failed
/// with "state_axes.limit: beyond 64"; the limit now stays within range.
#[test]
fn the_full_pendulum_map_exports_under_either_kernel() {
    for kernel in [Kernel::Thesis, Kernel::Gaussian] {
        let plant = Domain::Pendulum.plant();
        let mut cfg = TrainConfig::thesis(Domain::Pendulum, Method::BasLspi);
        cfg.features = FeatureSet::Full;
        cfg.kernel = kernel;
        let model = train_domain(
            Domain::Pendulum,
            plant.as_ref(),
            100,
            1,
            &cfg,
            vec![],
            |_| {},
        )
        .unwrap_or_else(|e| panic!("{kernel:?}: {e}"));
        let (blob, _) = export(&model).unwrap();
        AnyPolicy::from_blob(&blob).unwrap_or_else(|e| panic!("{kernel:?}: {e:?}"));
    }
}
