//! A uniform replay buffer of transitions (ring buffer, oldest overwritten first).

use rand::Rng;

pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    /// 1 where the episode terminated (no bootstrap); time-outs store 0.
    terminated: Vec<f32>,
    len: usize,
    next: usize,
}

/// A sampled minibatch, row-major.
pub struct Batch {
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub terminated: Vec<f32>,
}

impl ReplayBuffer {
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            capacity,
            obs_dim,
            act_dim,
            obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_obs: Vec::new(),
            terminated: Vec::new(),
            len: 0,
            next: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
    ) {
        let t = if terminated { 1.0 } else { 0.0 };
        if self.len < self.capacity {
            self.obs.extend_from_slice(obs);
            self.actions.extend_from_slice(action);
            self.rewards.push(reward);
            self.next_obs.extend_from_slice(next_obs);
            self.terminated.push(t);
            self.len += 1;
        } else {
            let (i, od, ad) = (self.next, self.obs_dim, self.act_dim);
            self.obs[i * od..(i + 1) * od].copy_from_slice(obs);
            self.actions[i * ad..(i + 1) * ad].copy_from_slice(action);
            self.rewards[i] = reward;
            self.next_obs[i * od..(i + 1) * od].copy_from_slice(next_obs);
            self.terminated[i] = t;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// `size` transitions drawn uniformly with replacement.
    pub fn sample(&self, size: usize, rng: &mut impl Rng) -> Batch {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let mut b = Batch {
            obs: Vec::with_capacity(size * od),
            actions: Vec::with_capacity(size * ad),
            rewards: Vec::with_capacity(size),
            next_obs: Vec::with_capacity(size * od),
            terminated: Vec::with_capacity(size),
        };
        for _ in 0..size {
            let i = rng.random_range(0..self.len);
            b.obs.extend_from_slice(&self.obs[i * od..(i + 1) * od]);
            b.actions
                .extend_from_slice(&self.actions[i * ad..(i + 1) * ad]);
            b.rewards.push(self.rewards[i]);
            b.next_obs
                .extend_from_slice(&self.next_obs[i * od..(i + 1) * od]);
            b.terminated.push(self.terminated[i]);
        }
        b
    }
}

/// Rows of `a` (`a_width` wide) and of `b` (`b_width` wide) side by side: the
/// (state, action) inputs of the critics and of the dynamics ensemble.
pub fn side_by_side(a: &[f32], a_width: usize, b: &[f32], b_width: usize) -> Vec<f32> {
    let mut x = Vec::with_capacity(a.len() + b.len());
    for (ra, rb) in a.chunks(a_width).zip(b.chunks(b_width)) {
        x.extend_from_slice(ra);
        x.extend_from_slice(rb);
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn overwrites_the_oldest_and_samples_only_stored_rows() {
        let mut r = ReplayBuffer::new(3, 1, 1);
        for i in 0..5 {
            let x = i as f32;
            r.push(&[x], &[x], x, &[x + 1.0], i == 4);
        }
        assert_eq!(r.len(), 3);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let b = r.sample(200, &mut rng);
        for k in 0..200 {
            assert!([2.0, 3.0, 4.0].contains(&b.obs[k]), "{}", b.obs[k]);
            assert_eq!(b.next_obs[k], b.obs[k] + 1.0);
            assert_eq!(b.terminated[k], if b.obs[k] == 4.0 { 1.0 } else { 0.0 });
        }
    }
}
