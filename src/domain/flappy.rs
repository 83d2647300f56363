//! FlappyBird (docs/METHOD.md §2.2): the pixel physics of the PLE game as modified by
//! the authors (one pipe per episode, a win on passing it, altitude rewards),
//! and the binning of its continuous quantities into the 420 / 630 lattice
//! states. The target world adds the pipe material: a low-gap pipe may be
//! copper, which turns the altitude rewards around. No learning, no IO.
//!
//! Order of one step (docs/METHOD.md §2.2, as in PLE's `FlappyBird.step` followed by
//! the authors' `SourceFlappyBird.step`): apply the action; pipe collisions
//! at the current positions; ground and ceiling at the current height; move
//! the bird; move the pipe; the win check on the moved pipe; the altitude
//! rewards on the moved bird. Every reward of the step is added up, so a
//! crash step still earns its altitude reward, as in the authors' code.

use super::{Domain, Lattice, Step, World};
use rand::Rng;

const SCREEN_H: f64 = 512.0;
const BIRD_X: f64 = 57.0;
const BIRD_H: f64 = 24.0;
/// pygame's `Rect.center` puts the left edge at `x - width / 2` rounded down.
const BIRD_LEFT: f64 = BIRD_X - 17.0;
const BIRD_RIGHT: f64 = BIRD_LEFT + 34.0;
const PIPE_HALF_W: f64 = 26.0;
const PIPE_GAP: f64 = 100.0;
const PIPE_SPEED: f64 = 4.0;
/// `screen width + pipe width + offset 0`.
const PIPE_START_X: f64 = 340.0;
const GAP_STARTS: [f64; 2] = [25.0, 150.0];
const LOW_GAP: f64 = 150.0;
const P_COPPER_LOW: f64 = 0.5;
const START_Y: f64 = 156.0;
const GRAVITY: f64 = 1.0;
const MAX_DROP_SPEED: f64 = 10.0;
const FLAP_POWER: f64 = 9.0;
const GROUND_Y: f64 = 0.79 * SCREEN_H - BIRD_H;
const CRASH_REWARD: f64 = -10.0;
const PASS_REWARD: f64 = 10.0;
const HIGH_Y: f64 = 50.0;
const LOW_Y: f64 = 200.0;
const ALTITUDE_BONUS: f64 = 0.1;
const COPPER_HIGH_PENALTY: f64 = -100.0;

pub const FLAP: usize = 0;
pub const NOTHING: usize = 1;
const COPPER: i32 = 0;
const STEEL: i32 = 1;

const SOURCE_COMPONENTS: &[&str] = &[
    "next_pipe_bottom_y",
    "next_pipe_dist_to_player",
    "next_pipe_top_y",
    "player_vel",
    "player_y",
];
const TARGET_COMPONENTS: &[&str] = &[
    "next_pipe_bottom_y",
    "next_pipe_dist_to_player",
    "next_pipe_top_y",
    "player_vel",
    "player_y",
    "type",
];

/// What a value below a component's first bin edge maps to. docs/METHOD.md §2.2 says "the
/// largest edge not above the value", which does not exist there. Only
/// `player_y` can get there (after the bird rises through the ceiling at
/// the end of a step; the crash comes on the next step whatever the action):
/// velocity never drops below -8 and the pipe distance never below 23.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BelowFirstEdge {
    /// The default: the first edge. The bird is then seen near the ceiling,
    /// where it really is, and only aliases with states that are about to
    /// hit the ceiling too.
    #[default]
    Clamp,
    /// The authors' behaviour: `np.digitize(v, edges) - 1` is -1, which
    /// indexes the last edge, so a bird above the screen looks as if it
    /// were near the ground. Kept for fidelity experiments.
    WrapToLast,
}

/// Map `v` to the index of the largest edge not above it.
#[inline]
pub fn bin_index(edges: &[i32], v: f64, below: BelowFirstEdge) -> usize {
    if v < f64::from(edges[0]) {
        return match below {
            BelowFirstEdge::Clamp => 0,
            BelowFirstEdge::WrapToLast => edges.len() - 1,
        };
    }
    // Edge lists have at most 7 entries: a scan beats a binary search.
    let mut k = 0;
    while k + 1 < edges.len() && f64::from(edges[k + 1]) <= v {
        k += 1;
    }
    k
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlappyOutcome {
    Running,
    Crashed,
    Passed,
}

/// The internal state of one FlappyBird episode, in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlappyEpisode {
    /// Bird centre height (0 at the top of the screen, growing downwards).
    pub y: f64,
    pub vel: f64,
    /// A flap is pending or under way.
    pub flapped: bool,
    /// The flap's thrust was applied on the previous update, which suppresses
    /// gravity on this one (PLE's `thrust_time != 0`).
    pub thrusting: bool,
    /// Pipe centre x.
    pub pipe_x: f64,
    /// Top of the pipe's gap.
    pub gap_start: f64,
    /// Always false in the source world.
    pub copper: bool,
    pub steps: u32,
    pub outcome: FlappyOutcome,
}

#[derive(Clone, Debug)]
pub struct Flappy {
    world: World,
    below: BelowFirstEdge,
    lattice: Lattice,
}

impl Flappy {
    pub fn new(world: World) -> Self {
        Self::with_binning(world, BelowFirstEdge::default())
    }

    pub fn with_binning(world: World, below: BelowFirstEdge) -> Self {
        let mut edges = vec![
            vec![125, 250],
            (0..=250).step_by(50).collect(),
            vec![25, 150],
            (-10..=10).step_by(5).collect(),
            (0..=300).step_by(50).collect(),
        ];
        if world == World::Target {
            edges.push(vec![COPPER, STEEL]);
        }
        let lattice = Lattice::new(edges, |c| {
            c[0] == c[2] + PIPE_GAP as i32 && (c.len() == 5 || c[5] == STEEL || f64::from(c[2]) == LOW_GAP)
        });
        Flappy {
            world,
            below,
            lattice,
        }
    }

    /// The episode state right after a reset with the given pipe (docs/METHOD.md §2.2:
    /// y 156, velocity 0, a pending flap). Exposed so tests and tools can
    /// set up a chosen pipe without searching seeds.
    pub fn start_episode(&self, gap_start: f64, copper: bool) -> FlappyEpisode {
        FlappyEpisode {
            y: START_Y,
            vel: 0.0,
            flapped: true,
            thrusting: false,
            pipe_x: PIPE_START_X,
            gap_start,
            copper: copper && self.world == World::Target,
            steps: 0,
            outcome: FlappyOutcome::Running,
        }
    }

    /// The altitude reward of this world for a bird ending a step at `y`.
    pub fn altitude_reward(&self, y: f64, copper: bool) -> f64 {
        if copper && self.world == World::Target {
            let mut r = 0.0;
            if y >= LOW_Y {
                r += ALTITUDE_BONUS;
            }
            if y <= HIGH_Y {
                r += COPPER_HIGH_PENALTY;
            }
            r
        } else if y <= HIGH_Y {
            ALTITUDE_BONUS
        } else {
            0.0
        }
    }

    fn hits_pipe(ep: &FlappyEpisode) -> bool {
        let x = ep.pipe_x;
        let in_pipe = x - PIPE_HALF_W - 20.0 <= BIRD_X && BIRD_X < x + PIPE_HALF_W;
        // pygame's rect collision between the bird's box and the pipe sprite
        // (which spans the whole screen height, so only x matters).
        let overlaps = BIRD_LEFT < x + PIPE_HALF_W && x - PIPE_HALF_W < BIRD_RIGHT;
        if !(in_pipe && overlaps) {
            return false;
        }
        // PLE: top `y - h/2 + 12 <= gap_start` (h = 24), bottom `y + h > gap_start + gap`.
        ep.y <= ep.gap_start || ep.y + BIRD_H > ep.gap_start + PIPE_GAP
    }

    /// PLE's `BirdPlayer.update` at 30 fps: gravity unless thrust is active,
    /// then the flap's single frame of thrust, then the move.
    fn update_bird(ep: &mut FlappyEpisode) {
        if ep.vel < MAX_DROP_SPEED && !ep.thrusting {
            ep.vel += GRAVITY;
        }
        if ep.flapped && !ep.thrusting {
            ep.thrusting = true;
            ep.vel -= FLAP_POWER;
        } else {
            ep.thrusting = false;
            ep.flapped = false;
        }
        ep.y += ep.vel;
    }

    fn passed(pipe_x: f64) -> bool {
        pipe_x - PIPE_HALF_W <= BIRD_X && BIRD_X < pipe_x - PIPE_HALF_W + PIPE_SPEED
    }

    #[inline]
    fn bins(&self, ep: &FlappyEpisode) -> [usize; 6] {
        let l = &self.lattice;
        let b = self.below;
        [
            bin_index(l.edges(0), ep.gap_start + PIPE_GAP, b),
            bin_index(l.edges(1), ep.pipe_x - BIRD_X, b),
            bin_index(l.edges(2), ep.gap_start, b),
            bin_index(l.edges(3), ep.vel, b),
            bin_index(l.edges(4), ep.y, b),
            // Edge index of the type equals its value (COPPER 0, STEEL 1).
            if ep.copper { 0 } else { 1 },
        ]
    }
}

impl Domain for Flappy {
    type Episode = FlappyEpisode;

    fn name(&self) -> &'static str {
        "flappy"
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
        2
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

    fn n_start_options(&self) -> usize {
        1
    }

    /// docs/METHOD.md §4.1: FlappyBird has no start split; its one option is open.
    fn split_starts<R: Rng + ?Sized>(&self, _percent_data: f64, _rng: &mut R) -> Vec<usize> {
        vec![0]
    }

    fn reset<R: Rng + ?Sized>(&self, _allowed_starts: &[usize], rng: &mut R) -> FlappyEpisode {
        let gap_start = GAP_STARTS[rng.random_range(0..GAP_STARTS.len())];
        let copper =
            self.world == World::Target && gap_start == LOW_GAP && rng.random::<f64>() < P_COPPER_LOW;
        self.start_episode(gap_start, copper)
    }

    fn observe(&self, ep: &FlappyEpisode) -> usize {
        let bins = self.bins(ep);
        let n = self.lattice.n_components();
        self.lattice
            .id_of_indices(&bins[..n])
            .expect("binned flappy state is in the lattice")
    }

    fn step<R: Rng + ?Sized>(&self, ep: &mut FlappyEpisode, action: usize, _rng: &mut R) -> Step {
        debug_assert_eq!(ep.outcome, FlappyOutcome::Running, "step after the end");
        match action {
            // PLE only flaps while the bird is below -2 * height; a bird that
            // high has already crashed on the ceiling, so the guard is moot.
            FLAP => {
                ep.vel = 0.0;
                ep.flapped = true;
            }
            NOTHING => {}
            _ => panic!("flappy has no action {action}"),
        }
        ep.steps += 1;
        let mut reward = 0.0;
        let crashed = Self::hits_pipe(ep) || ep.y >= GROUND_Y || ep.y <= 0.0;
        // PLE also awards a pass here, on the pipe's position before it moves
        // (x = 80); but that position is first reached after the move of
        // step 65, which already ends the episode through the win check
        // below, so the early award can never fire and is left out.
        Self::update_bird(ep);
        ep.pipe_x -= PIPE_SPEED;
        if crashed {
            reward += CRASH_REWARD;
            ep.outcome = FlappyOutcome::Crashed;
        }
        if Self::passed(ep.pipe_x) {
            reward += PASS_REWARD;
            // A crash on the winning step still counts its -10 (both are
            // added in the authors' code); the outcome records the crash.
            if !crashed {
                ep.outcome = FlappyOutcome::Passed;
            }
        }
        reward += self.altitude_reward(ep.y, ep.copper);
        Step {
            reward,
            done: ep.outcome != FlappyOutcome::Running,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::testkit::rng;

    /// Flap whenever the bird would otherwise sink below `aim` next step.
    fn hold_altitude(ep: &FlappyEpisode, aim: f64) -> usize {
        if ep.y + ep.vel + 1.0 > aim && ep.vel >= 0.0 {
            FLAP
        } else {
            NOTHING
        }
    }

    #[test]
    fn state_counts() {
        assert_eq!(Flappy::new(World::Source).n_states(), 420);
        assert_eq!(Flappy::new(World::Target).n_states(), 630);
        let t = Flappy::new(World::Target);
        assert!(
            (0..630)
                .map(|i| t.state(i))
                .filter(|c| c[5] == COPPER)
                .all(|c| c[2] == 150)
        );
    }

    #[test]
    fn binning_rule() {
        let vel: Vec<i32> = (-10..=10).step_by(5).collect();
        let y: Vec<i32> = (0..=300).step_by(50).collect();
        let c = BelowFirstEdge::Clamp;
        assert_eq!(vel[bin_index(&vel, -8.0, c)], -10);
        assert_eq!(vel[bin_index(&vel, -5.0, c)], -5);
        assert_eq!(vel[bin_index(&vel, -0.5, c)], -5);
        assert_eq!(vel[bin_index(&vel, 9.0, c)], 5);
        assert_eq!(vel[bin_index(&vel, 10.0, c)], 10);
        assert_eq!(y[bin_index(&y, 49.9, c)], 0);
        assert_eq!(y[bin_index(&y, 50.0, c)], 50);
        assert_eq!(y[bin_index(&y, 387.0, c)], 300);
        assert_eq!(y[bin_index(&y, -3.0, c)], 0);
        assert_eq!(y[bin_index(&y, -3.0, BelowFirstEdge::WrapToLast)], 300);
        // The first observation: gap 25, distance 340 - 57 = 283.
        let s = Flappy::new(World::Source);
        let e = s.start_episode(25.0, false);
        assert_eq!(s.state(s.observe(&e)), &[125, 250, 25, 0, 150]);
        let t = Flappy::new(World::Target);
        let e = t.start_episode(150.0, true);
        assert_eq!(t.state(t.observe(&e)), &[250, 250, 150, 0, 150, 0]);
    }

    #[test]
    fn never_flapping_hits_the_ground_on_step_43() {
        // By hand: the pending start flap gives v = 0 + 1 - 9 = -8 on step 1
        // (y 156 -> 148); step 2 has no gravity (thrust frame): y 140. Then
        // v = -7, -6, ..., 10 on steps 3..20, summing to 27: y = 167 after
        // step 20. At +10 a step, y = 167 + 10 t first reaches the ground
        // line 0.79 * 512 - 24 = 380.48 for t = 22: y = 387 after step 42.
        // The ground check uses the height before the move, so the crash is
        // on step 43, well before the pipe arrives (step 62).
        let f = Flappy::new(World::Source);
        let mut r = rng(0);
        let mut e = f.start_episode(25.0, false);
        let mut steps = 0;
        let last = loop {
            steps += 1;
            let st = f.step(&mut e, NOTHING, &mut r);
            if steps == 1 {
                assert_eq!((e.y, e.vel), (148.0, -8.0));
            }
            if steps == 20 {
                assert_eq!((e.y, e.vel), (167.0, 10.0));
            }
            if st.done {
                break st;
            }
        };
        assert_eq!(steps, 43);
        assert_eq!(last.reward, -10.0);
        assert_eq!(e.outcome, FlappyOutcome::Crashed);
    }

    #[test]
    fn flapping_every_step_alternates_thrust() {
        // A flap during the thrust frame is swallowed: v = 0 and y stays.
        let f = Flappy::new(World::Source);
        let mut r = rng(0);
        let mut e = f.start_episode(25.0, false);
        f.step(&mut e, FLAP, &mut r);
        assert_eq!((e.y, e.vel), (148.0, -8.0));
        f.step(&mut e, FLAP, &mut r);
        assert_eq!((e.y, e.vel), (148.0, 0.0));
        f.step(&mut e, FLAP, &mut r);
        assert_eq!((e.y, e.vel), (140.0, -8.0));
    }

    #[test]
    fn passing_the_pipe_wins_on_step_65() {
        for (gap, copper) in [(25.0, false), (150.0, false), (150.0, true)] {
            let t = Flappy::new(World::Target);
            let mut r = rng(0);
            let mut e = t.start_episode(gap, copper);
            // Middle of the safe band (gap, gap + 76].
            let aim = gap + 50.0;
            let mut total = 0.0;
            let last = loop {
                let a = hold_altitude(&e, aim);
                let st = t.step(&mut e, a, &mut r);
                total += st.reward;
                assert!(e.y > gap && e.y + 24.0 <= gap + 100.0 || e.steps < 40);
                if st.done {
                    break st;
                }
            };
            assert_eq!(e.steps, 65, "gap {gap}");
            assert_eq!(e.outcome, FlappyOutcome::Passed);
            // The last step is the win plus that step's altitude reward.
            let alt = t.altitude_reward(e.y, e.copper);
            assert_eq!(last.reward, 10.0 + alt);
            assert!(total >= 10.0, "gap {gap}: total {total}");
        }
    }

    #[test]
    fn pipe_is_over_the_bird_from_step_62() {
        // Holding y near 100 is safe under the high gap (25..125 with the
        // bird's 24 px) only until the low gap's pipe arrives: a bird at
        // y <= 150 crashes on the low pipe's top part exactly on step 62.
        let f = Flappy::new(World::Source);
        let mut r = rng(0);
        let mut e = f.start_episode(150.0, false);
        loop {
            let a = hold_altitude(&e, 100.0);
            if f.step(&mut e, a, &mut r).done {
                break;
            }
        }
        assert_eq!(e.outcome, FlappyOutcome::Crashed);
        assert_eq!(e.steps, 62);
    }

    #[test]
    fn altitude_rewards() {
        let s = Flappy::new(World::Source);
        let t = Flappy::new(World::Target);
        let mut r = rng(0);
        let at = |d: &Flappy, y: f64, copper: bool, r: &mut _| {
            let mut e = d.start_episode(150.0, copper);
            e.y = y;
            e.flapped = false;
            // Nothing: gravity adds 1 to the velocity and moves the bird 1.
            d.step(&mut e, NOTHING, r).reward
        };
        // Source: +0.1 at y <= 50 (after the move), nothing elsewhere.
        assert_eq!(at(&s, 40.0, false, &mut r), 0.1);
        assert_eq!(at(&s, 49.0, false, &mut r), 0.1);
        assert_eq!(at(&s, 50.0, false, &mut r), 0.0);
        assert_eq!(at(&s, 250.0, false, &mut r), 0.0);
        // Copper: +0.1 at y >= 200, -100 at y <= 50.
        assert_eq!(at(&t, 250.0, true, &mut r), 0.1);
        assert_eq!(at(&t, 199.0, true, &mut r), 0.1);
        assert_eq!(at(&t, 198.0, true, &mut r), 0.0);
        assert_eq!(at(&t, 40.0, true, &mut r), -100.0);
        assert_eq!(at(&t, 100.0, true, &mut r), 0.0);
        // Steel pipes in the target reward like the source.
        assert_eq!(at(&t, 40.0, false, &mut r), 0.1);
        assert_eq!(at(&t, 250.0, false, &mut r), 0.0);
        // The source ignores a copper flag.
        assert_eq!(at(&s, 40.0, true, &mut r), 0.1);
    }

    #[test]
    fn ceiling_crash_is_checked_before_the_move() {
        let f = Flappy::new(World::Source);
        let mut r = rng(0);
        let mut e = f.start_episode(25.0, false);
        e.y = 5.0;
        e.flapped = false;
        e.vel = -8.0;
        e.thrusting = true;
        let st = f.step(&mut e, NOTHING, &mut r);
        assert!(!st.done, "y = 5 is below the ceiling");
        assert_eq!(e.y, -3.0);
        assert_eq!(f.state(f.observe(&e))[4], 0, "clamped to the first edge");
        let wrap = Flappy::with_binning(World::Source, BelowFirstEdge::WrapToLast);
        assert_eq!(wrap.state(wrap.observe(&e))[4], 300);
        let st = f.step(&mut e, NOTHING, &mut r);
        assert!(st.done);
        // The crash step keeps its altitude bonus (bird still high).
        assert_eq!(st.reward, -10.0 + 0.1);
    }

    #[test]
    fn reset_draws_gaps_and_copper_per_spec() {
        let t = Flappy::new(World::Target);
        let mut r = rng(5);
        let (mut low, mut copper) = (0, 0);
        for _ in 0..4000 {
            let e = t.reset(&[0], &mut r);
            assert!(e.gap_start == 25.0 || e.gap_start == 150.0);
            if e.gap_start == 150.0 {
                low += 1;
                copper += e.copper as u32;
            } else {
                assert!(!e.copper);
            }
            assert_eq!((e.y, e.vel, e.flapped), (156.0, 0.0, true));
        }
        assert!((f64::from(low) / 4000.0 - 0.5).abs() < 0.04);
        assert!((f64::from(copper) / f64::from(low) - 0.5).abs() < 0.05);
        let s = Flappy::new(World::Source);
        assert!((0..500).all(|_| !s.reset(&[0], &mut r).copper));
        assert_eq!(s.split_starts(0.8, &mut r), vec![0]);
    }
}
