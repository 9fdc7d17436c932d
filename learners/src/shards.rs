//! How an update's passes split over threads (`update_shards`): the
//! minibatch in parts of rows, each pass run part by part on the pool's
//! threads, the parts' gradients added in part order so that results never
//! depend on the thread count. Generic over what a part holds; the update
//! itself (learners/src/agent.rs) owns its parts. With one part every pass
//! runs in place, which is the reference the sharded update is tested
//! against (agent.rs's tests: every gradient of a two-part update within
//! rounding of the one-part update's).

use crate::nn::Params;

/// Runs `pass` on every part: on the current rayon pool's threads when
/// there are several, in place when there is one.
pub(crate) fn each_part<T: Send>(parts: &mut [T], pass: impl Fn(&mut T) + Sync + Send) {
    use rayon::prelude::*;
    if parts.len() == 1 {
        pass(&mut parts[0]);
    } else {
        parts.par_iter_mut().for_each(pass);
    }
}

/// Adds the later parts' gradients of one network (`pick` finds them in a
/// part) into the first part's, in part order, so that the sum does not
/// depend on the threads.
pub(crate) fn add_part_grads<T, P: Params<f32>>(
    parts: &mut [T],
    pick: impl Fn(&mut T) -> Option<&mut P>,
) {
    let (first, rest) = parts.split_at_mut(1);
    let Some(total) = pick(&mut first[0]) else {
        return;
    };
    for part in rest {
        if let Some(g) = pick(part) {
            for k in 0..total.tensor_count() {
                for (t, &v) in total.tensor_mut(k).iter_mut().zip(g.tensor(k)) {
                    *t += v;
                }
            }
        }
    }
}

/// The rows of each of `shards` parts of a minibatch of `batch`: as even
/// as possible, the first parts one row longer.
pub(crate) fn part_sizes(batch: usize, shards: usize) -> Vec<usize> {
    (0..shards)
        .map(|i| batch / shards + usize::from(i < batch % shards))
        .collect()
}

/// `a` and `b` on two threads of the current pool when `parallel`, else
/// one after the other here.
pub(crate) fn join_if<A: Send, B: Send>(
    parallel: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if parallel {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}
