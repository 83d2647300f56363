//! Catcher (docs/METHOD.md §2.1): a paddle at the bottom catches a fruit falling one
//! 50-px cell per step. The target world adds the fruit type; bad fruit
//! (only ever started in the right half) rewards keeping away. This file
//! holds the dynamics, rewards, state enumeration, start-column split and the
//! exact (deterministic) transition model; it does no learning and no IO.

use super::{Domain, Lattice, Outcome, Step, TabularModel, World, sample_distinct};
use rand::Rng;

/// Cell size: the player moves, and the fruit falls, one cell per step.
const CELL: i32 = 50;
/// Columns 0..COLS, x = CELL * column.
const COLS: usize = 10;
const MAX_X: i32 = CELL * (COLS as i32 - 1);
/// The fruit row at which the episode ends; never part of the state space.
const GROUND_Y: i32 = 450;
/// Columns at or right of this may carry bad fruit.
const RIGHT_HALF_X: i32 = 250;
const P_GOOD_RIGHT: f64 = 0.5;
const BAD: i32 = 0;
const GOOD: i32 = 1;
const CATCH_BAD_REWARD: f64 = -100.0;

pub const LEFT: usize = 0;
pub const RIGHT: usize = 1;
pub const STAY: usize = 2;

const SOURCE_COMPONENTS: &[&str] = &["player_x", "fruit_x", "fruit_y"];
const TARGET_COMPONENTS: &[&str] = &["player_x", "fruit_x", "fruit_y", "type"];

#[derive(Clone, Debug)]
pub struct Catcher {
    world: World,
    lattice: Lattice,
}

/// One Catcher episode. Fields are pixel positions on the 50-px lattice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CatcherEpisode {
    pub player_x: i32,
    pub fruit_x: i32,
    pub fruit_y: i32,
    /// Always false in the source world.
    pub bad: bool,
}

impl Catcher {
    pub fn new(world: World) -> Self {
        let xs: Vec<i32> = (0..COLS as i32).map(|c| c * CELL).collect();
        let ys: Vec<i32> = (0..GROUND_Y / CELL).map(|r| r * CELL).collect();
        let lattice = match world {
            World::Source => Lattice::new(vec![xs.clone(), xs, ys], |_| true),
            World::Target => Lattice::new(vec![xs.clone(), xs, ys, vec![BAD, GOOD]], |c| {
                c[3] == GOOD || c[1] >= RIGHT_HALF_X
            }),
        };
        Catcher { world, lattice }
    }

    /// The reward of this world once the player is at `player_x` and the
    /// fruit has fallen to its new row.
    pub fn reward(&self, player_x: i32, fruit_x: i32, bad: bool) -> f64 {
        let dist = (player_x - fruit_x).abs();
        if bad && self.world == World::Target {
            if dist == 0 {
                CATCH_BAD_REWARD
            } else {
                f64::from(dist) / f64::from(CELL)
            }
        } else {
            f64::from(MAX_X - dist) / f64::from(CELL)
        }
    }

    fn moved(player_x: i32, action: usize) -> i32 {
        let dx = match action {
            LEFT => -CELL,
            RIGHT => CELL,
            STAY => 0,
            _ => panic!("catcher has no action {action}"),
        };
        (player_x + dx).clamp(0, MAX_X)
    }

    fn id_of_parts(&self, player_x: i32, fruit_x: i32, fruit_y: i32, bad: bool) -> Option<usize> {
        let px = (player_x / CELL) as usize;
        let fx = (fruit_x / CELL) as usize;
        let fy = (fruit_y / CELL) as usize;
        match self.world {
            World::Source => self.lattice.id_of_indices(&[px, fx, fy]),
            // Edge index of the type equals its value (BAD = 0, GOOD = 1).
            World::Target => self.lattice.id_of_indices(&[px, fx, fy, if bad { 0 } else { 1 }]),
        }
    }
}

impl Domain for Catcher {
    type Episode = CatcherEpisode;

    fn name(&self) -> &'static str {
        "catcher"
    }

    fn world(&self) -> World {
        self.world
    }

    fn component_names(&self) -> &'static [&'static str] {
        match self.world {
            World::Source => SOURCE_COMPONENTS,
            World::Target => TARGET_COMPONENTS,
        }
    }

    fn n_actions(&self) -> usize {
        3
    }

    fn n_states(&self) -> usize {
        self.lattice.n_states()
    }

    fn state(&self, id: usize) -> &[i32] {
        self.lattice.state(id)
    }

    fn state_id(&self, comps: &[i32]) -> Option<usize> {
        self.lattice.id_of(comps)
    }

    /// Option `i` is the fruit start column `x = 50 i`.
    fn n_start_options(&self) -> usize {
        COLS
    }

    /// docs/METHOD.md §4.1: `floor(percent_data * 5)` of the five left and of the five
    /// right columns (4 of each at 0.8). At least one per half is kept so an
    /// episode can always start.
    fn split_starts<R: Rng + ?Sized>(&self, percent_data: f64, rng: &mut R) -> Vec<usize> {
        let half = COLS / 2;
        // The tiny epsilon keeps e.g. 0.6 * 5 = 2.9999999999999996 at 3.
        let k = ((percent_data * half as f64 + 1e-9).floor() as usize).clamp(1, half);
        let left: Vec<usize> = (0..half).collect();
        let right: Vec<usize> = (half..COLS).collect();
        let mut starts = sample_distinct(&left, k, rng);
        starts.extend(sample_distinct(&right, k, rng));
        starts.sort_unstable();
        starts
    }

    fn reset<R: Rng + ?Sized>(&self, allowed_starts: &[usize], rng: &mut R) -> CatcherEpisode {
        assert!(!allowed_starts.is_empty(), "no allowed start columns");
        // Draw order (player, then fruit column, then type) follows the
        // authors' game, which builds the paddle before the fruit.
        let player_x = rng.random_range(0..COLS as i32) * CELL;
        let col = allowed_starts[rng.random_range(0..allowed_starts.len())];
        assert!(col < COLS, "start option {col} out of range");
        let fruit_x = col as i32 * CELL;
        let bad =
            self.world == World::Target && fruit_x >= RIGHT_HALF_X && rng.random::<f64>() >= P_GOOD_RIGHT;
        CatcherEpisode {
            player_x,
            fruit_x,
            fruit_y: 0,
            bad,
        }
    }

    fn observe(&self, ep: &CatcherEpisode) -> usize {
        self.id_of_parts(ep.player_x, ep.fruit_x, ep.fruit_y, ep.bad)
            .expect("observe called on a finished catcher episode")
    }

    fn step<R: Rng + ?Sized>(&self, ep: &mut CatcherEpisode, action: usize, _rng: &mut R) -> Step {
        ep.player_x = Self::moved(ep.player_x, action);
        ep.fruit_y = (ep.fruit_y + CELL).min(GROUND_Y);
        Step {
            reward: self.reward(ep.player_x, ep.fruit_x, ep.bad),
            done: ep.fruit_y >= GROUND_Y,
        }
    }

    /// Catcher is deterministic once the type is part of the state, so every
    /// (state, action) has exactly one outcome.
    fn model(&self) -> Option<TabularModel> {
        let n_actions = self.n_actions();
        let mut outcomes = Vec::with_capacity(self.n_states() * n_actions);
        for id in 0..self.n_states() {
            let c = self.state(id);
            let (px, fx, fy) = (c[0], c[1], c[2]);
            let bad = self.world == World::Target && c[3] == BAD;
            for a in 0..n_actions {
                let npx = Self::moved(px, a);
                let nfy = fy + CELL;
                let next = if nfy >= GROUND_Y {
                    None
                } else {
                    Some(self.id_of_parts(npx, fx, nfy, bad).expect("next state exists"))
                };
                outcomes.push(vec![Outcome {
                    prob: 1.0,
                    next,
                    reward: self.reward(npx, fx, bad),
                }]);
            }
        }
        Some(TabularModel {
            n_states: self.n_states(),
            n_actions,
            outcomes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::testkit::rng;

    fn ep(player_x: i32, fruit_x: i32, bad: bool) -> CatcherEpisode {
        CatcherEpisode {
            player_x,
            fruit_x,
            fruit_y: 0,
            bad,
        }
    }

    #[test]
    fn state_counts() {
        assert_eq!(Catcher::new(World::Source).n_states(), 900);
        assert_eq!(Catcher::new(World::Target).n_states(), 1350);
    }

    #[test]
    fn bad_fruit_states_only_in_right_half() {
        let t = Catcher::new(World::Target);
        let bad: Vec<&[i32]> = (0..t.n_states())
            .map(|i| t.state(i))
            .filter(|c| c[3] == BAD)
            .collect();
        assert_eq!(bad.len(), 450);
        assert!(bad.iter().all(|c| c[1] >= 250));
        assert!((0..t.n_states()).all(|i| t.state(i)[2] < 450));
    }

    #[test]
    fn episode_lasts_nine_steps_in_both_worlds() {
        for world in [World::Source, World::Target] {
            let c = Catcher::new(world);
            let mut r = rng(1);
            for _ in 0..50 {
                let mut e = c.reset(&c.all_starts(), &mut r);
                let mut steps = 0;
                loop {
                    let _ = c.observe(&e);
                    steps += 1;
                    if c.step(&mut e, r.random_range(0..3), &mut r).done {
                        break;
                    }
                }
                assert_eq!(steps, 9);
                assert_eq!(e.fruit_y, 450);
            }
        }
    }

    #[test]
    fn rewards_follow_spec() {
        let s = Catcher::new(World::Source);
        let t = Catcher::new(World::Target);
        let mut r = rng(0);
        // Source: player at 100 moves right to 150 under fruit at 300: distance 150.
        let mut e = ep(100, 300, false);
        assert_eq!(s.step(&mut e, RIGHT, &mut r).reward, (450.0 - 150.0) / 50.0);
        // Directly under a good fruit: the maximum 9.
        let mut e = ep(300, 300, false);
        assert_eq!(s.step(&mut e, STAY, &mut r).reward, 9.0);
        assert_eq!(t.step(&mut ep(300, 300, false), STAY, &mut r).reward, 9.0);
        // Bad fruit: under it is -100, otherwise |x_p - x_f| / 50.
        assert_eq!(t.step(&mut ep(300, 300, true), STAY, &mut r).reward, -100.0);
        assert_eq!(t.step(&mut ep(250, 300, true), RIGHT, &mut r).reward, -100.0);
        assert_eq!(t.step(&mut ep(0, 450, true), STAY, &mut r).reward, 9.0);
        assert_eq!(t.step(&mut ep(300, 450, true), LEFT, &mut r).reward, 4.0);
        // The source never sees the type, even if an episode carries it.
        assert_eq!(s.step(&mut ep(300, 300, true), STAY, &mut r).reward, 9.0);
    }

    #[test]
    fn player_is_clamped_at_edges() {
        let c = Catcher::new(World::Source);
        let mut r = rng(0);
        let mut e = ep(0, 0, false);
        c.step(&mut e, LEFT, &mut r);
        assert_eq!(e.player_x, 0);
        let mut e = ep(450, 0, false);
        c.step(&mut e, RIGHT, &mut r);
        assert_eq!(e.player_x, 450);
        let mut e = ep(400, 0, false);
        c.step(&mut e, RIGHT, &mut r);
        assert_eq!(e.player_x, 450);
    }

    #[test]
    fn reset_respects_allowed_columns_and_type_rule() {
        let t = Catcher::new(World::Target);
        let mut r = rng(3);
        let allowed = [1, 6, 9];
        let mut bad_right = 0;
        let mut right = 0;
        for _ in 0..4000 {
            let e = t.reset(&allowed, &mut r);
            assert!([50, 300, 450].contains(&e.fruit_x));
            assert_eq!(e.fruit_y, 0);
            if e.fruit_x < 250 {
                assert!(!e.bad);
            } else {
                right += 1;
                bad_right += e.bad as u32;
            }
        }
        let share = f64::from(bad_right) / f64::from(right);
        assert!((share - 0.5).abs() < 0.05, "bad share {share}");
        let s = Catcher::new(World::Source);
        assert!((0..500).all(|_| !s.reset(&allowed, &mut r).bad));
    }

    #[test]
    fn split_takes_four_of_each_half() {
        let c = Catcher::new(World::Source);
        let mut r = rng(11);
        let mut seen_different = false;
        let first = c.split_starts(0.8, &mut r);
        for _ in 0..20 {
            let s = c.split_starts(0.8, &mut r);
            assert_eq!(s.len(), 8);
            assert!(s.windows(2).all(|w| w[0] < w[1]));
            assert_eq!(s.iter().filter(|&&x| x < 5).count(), 4);
            seen_different |= s != first;
        }
        assert!(seen_different);
        assert_eq!(c.split_starts(1.0, &mut r), (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn model_agrees_with_step() {
        let t = Catcher::new(World::Target);
        let m = t.model().unwrap();
        let mut r = rng(0);
        for id in 0..t.n_states() {
            let c = t.state(id);
            for a in 0..3 {
                let mut e = CatcherEpisode {
                    player_x: c[0],
                    fruit_x: c[1],
                    fruit_y: c[2],
                    bad: c[3] == BAD,
                };
                let st = t.step(&mut e, a, &mut r);
                let o = m.outcomes(id, a);
                assert_eq!(o.len(), 1);
                assert_eq!(o[0].reward, st.reward);
                assert_eq!(o[0].next.is_none(), st.done);
                if let Some(n) = o[0].next {
                    assert_eq!(n, t.observe(&e));
                }
            }
        }
    }
}
