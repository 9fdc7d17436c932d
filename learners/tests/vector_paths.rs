//! The networks' loops and products run on the widest vector extension
//! the CPU has (`learners::nn::simd`); a training run must not depend on
//! which. Regression for the AVX-512 and AVX2 variants of the elementwise
//! loops and of the product kernel (`nn::gemm`): each is trained here on
//! every variant this machine runs and compared bit for bit. (Own test
//! binary: forcing a variant is global to the process.)

mod common;

use learners::nn::simd::{self, Path};
use learners::train::Trainer;
use learners::Algo;

#[test]
fn training_gives_the_same_bits_on_every_vector_path() {
    let variants: Vec<Path> = [Path::Baseline, Path::Avx2, Path::Avx512]
        .into_iter()
        .filter(|p| p.available())
        .collect();
    for (algo, twin, seq_len, shards) in [
        (Algo::Concomm, false, 1, 1),
        (Algo::Concomm, true, 2, 2),
        (Algo::Ddpg, false, 1, 1),
    ] {
        let dir = common::temp_dir(&format!("paths-{}-{twin}", algo.name()));
        let run = |path| {
            simd::force(Some(path));
            let mut c = common::tiny_config(&dir, algo, 400);
            c.warmup_steps = 100;
            c.eval_every = 200;
            c.twin_critics = twin;
            c.seq_len = seq_len;
            c.update_shards = shards;
            let mut t = Trainer::new(c).unwrap();
            t.run(None, false).unwrap();
            simd::force(None);
            let rows: Vec<_> = t
                .state
                .rows
                .iter()
                .map(|r| (r.step, r.avg_reward.to_bits(), r.critic_loss.to_bits()))
                .collect();
            assert!(t.state.agent.updates > 200);
            (common::weight_bits(&t), rows)
        };
        let baseline = run(Path::Baseline);
        for &path in &variants[1..] {
            assert!(
                run(path) == baseline,
                "{} twin={twin} seq_len={seq_len}: {path:?} differs from the baseline",
                algo.name()
            );
        }
    }
}
