//! Real exported blobs under attack: every bit flip and truncation of a bicycle blob, the
//! same seed giving the same bicycle blob, and a short mutational fuzz run of the loader
//! over real pendulum, bicycle and double-integrator blobs (the long run is `fuzz/`).
use std::sync::OnceLock;

use bas_e2e::fuzz::{blob_case, Mutator, Stats};
use bas_embedded::{AnyPolicy, BicyclePolicy, Error, Kernel, PendulumPolicy};
use bas_train::export::export;
use bas_train::plant::Domain;
use bas_train::train::{train_domain, Method, TrainConfig};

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

fn is_blob_error(e: &Error) -> bool {
    matches!(
        e,
        Error::BadMagic
            | Error::UnsupportedVersion { .. }
            | Error::Truncated { .. }
            | Error::TrailingBytes { .. }
            | Error::BadChecksum { .. }
            | Error::Capacity { .. }
            | Error::Decode
            | Error::Invalid(_)
    )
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

#[test]
fn every_bit_flip_and_truncation_of_the_bicycle_blob_is_refused() {
    walk(bicycle());
}

#[test]
fn every_bit_flip_and_truncation_of_a_blob_with_a_trailer_is_refused() {
    let b = &blobs()[3].1;
    let trailer = u16::from_le_bytes([b[10], b[11]]);
    eprintln!(
        "Gaussian pendulum blob: {} bytes, trailer {trailer} bytes",
        b.len()
    );
    walk(b);
}

fn walk(b: &[u8]) {
    assert!(AnyPolicy::from_blob(b).is_ok());
    for i in 0..b.len() {
        for bit in 0..8 {
            let mut c = b.to_vec();
            c[i] ^= 1 << bit;
            for e in [
                BicyclePolicy::from_blob(&c).unwrap_err(),
                AnyPolicy::from_blob(&c).unwrap_err(),
            ] {
                assert!(is_blob_error(&e), "byte {i} bit {bit}: {e:?}");
            }
        }
    }
    for n in 0..b.len() {
        for e in [
            BicyclePolicy::from_blob(&b[..n]).unwrap_err(),
            AnyPolicy::from_blob(&b[..n]).unwrap_err(),
        ] {
            assert!(
                matches!(e, Error::Truncated { .. }),
                "truncated to {n}: {e:?}"
            );
        }
    }
    let mut longer = b.to_vec();
    longer.push(0);
    assert!(matches!(
        BicyclePolicy::from_blob(&longer),
        Err(Error::TrailingBytes { .. })
    ));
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
