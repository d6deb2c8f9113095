//! How fast sim time runs in the window and the page: paused, a step at a time, at a speed, or as
//! fast as the machine allows; by default every capture instant is rendered and every frame pair
//! is processed (sim time slows where the machine cannot keep up, and the real-time factor says
//! so), or, in real time, captures the machine has no time for are skipped and counted.

use bevy::platform::time::Instant;

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;

use crate::sim::capture::CaptureQueue;
use crate::sim::clock::SimClock;

/// How sim time is paced (a resource of the window and the page).
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct Pace {
    /// No sim time passes (but for [`Pace::step`]).
    pub paused: bool,
    /// Sim seconds per wall second; `None`: as fast as the machine allows.
    pub speed: Option<f64>,
    /// Wall-clock real time: steps as time passes, captures the machine has no time for skipped.
    /// Otherwise every capture instant is rendered and its frame pair processed before sim time
    /// goes past it.
    pub real_time: bool,
    /// A single step asked for while paused.
    pub step: Option<Step>,
}

impl Default for Pace {
    fn default() -> Self {
        Self {
            paused: false,
            speed: Some(1.0),
            real_time: false,
            step: None,
        }
    }
}

/// A single step of sim time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// To the next capture instant: one capture period.
    Capture,
    /// One physics step.
    Physics,
}

/// Wall seconds since the last update (set by [`measure_wall`] each update; tests set it).
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq)]
pub struct WallDelta(pub f64);

/// What pacing has done: for the readout's real-time factor and skipped captures.
#[derive(Resource, Clone, Debug, Default)]
pub struct PaceStats {
    /// Sim seconds owed by the wall clock at the speed asked for, not yet run.
    budget_s: f64,
    /// Wall seconds so far.
    wall_s: f64,
    /// Capture instants passed without a frame pair rendered (real-time pacing only).
    pub skipped_captures: u64,
    /// Recent (wall s, sim s) samples, for the real-time factor.
    samples: std::collections::VecDeque<(f64, f64)>,
}

impl PaceStats {
    /// Sim seconds per wall second over the last two seconds or so.
    pub fn realtime_factor(&self) -> Option<f64> {
        let (&(t0, s0), &(t1, s1)) = (self.samples.front()?, self.samples.back()?);
        let wall = t1 - t0;
        (wall > 0.2).then(|| (s1 - s0) / wall)
    }
}

/// Measures the wall time since the last update (first in each update).
pub fn measure_wall(mut delta: ResMut<WallDelta>, mut last: Local<Option<Instant>>) {
    let now = Instant::now();
    delta.0 = last.map_or(0.0, |l| (now - l).as_secs_f64()).min(0.25);
    *last = Some(now);
}

/// The steps of this update: how many physics steps to run, given the pacing, the sim
/// seconds the wall clock owes (`budget_s`), the clock, and which frame pairs have come back.
/// Pure, for the tests: the system [`pace_sim`] feeds it.
pub fn steps_for(
    pace: &Pace,
    budget_s: f64,
    clock: &SimClock,
    queue: Option<&CaptureQueue>,
) -> u64 {
    let to_capture = clock.steps_to_capture();
    let mut steps = if pace.paused {
        match pace.step {
            Some(Step::Capture) => to_capture,
            Some(Step::Physics) => 1,
            None => 0,
        }
    } else {
        let owed = match pace.speed {
            Some(_) => (budget_s / clock.dt).floor().max(0.0) as u64,
            None => to_capture,
        };
        match pace.real_time {
            // At most a few capture periods an update, however far behind.
            true => owed.min(4 * clock.steps_per_capture),
            // Never past the next capture instant: it is rendered in this update.
            false => owed.min(to_capture),
        }
    };
    let Some(queue) = queue else {
        return steps;
    };
    // Paused, a step waits for warming cameras whole.
    if pace.paused && queue.warming_up {
        return 0;
    }
    // Never onto a step that the capture queue holds sim time short of (the headless stepper's
    // rule); in real time only the cameras' warm-up holds it (late frame pairs are skipped).
    let holds = |step| match pace.real_time {
        true => queue.warming_holds(clock, step),
        false => queue.holds(clock, step),
    };
    while steps > 0 && holds(clock.step + steps) {
        steps -= 1;
    }
    steps
}

/// Paces sim time: decides this update's physics steps (first in each update).
pub fn pace_sim(
    (mut pace, mut stats, wall): (ResMut<Pace>, ResMut<PaceStats>, Res<WallDelta>),
    clock: Res<SimClock>,
    queue: Option<Res<CaptureQueue>>,
    mut strategy: ResMut<TimeUpdateStrategy>,
) {
    let wall = wall.0;
    stats.wall_s += wall;
    let now = stats.wall_s;
    if !pace.paused
        && let Some(speed) = pace.speed
    {
        stats.budget_s += wall * speed;
    }
    let steps = steps_for(&pace, stats.budget_s, &clock, queue.as_deref());
    if pace.real_time {
        // Capture instants this update will pass beyond the one it renders.
        let spc = clock.steps_per_capture;
        let passed = (clock.step + steps) / spc - clock.step / spc;
        stats.skipped_captures += passed.saturating_sub(1);
    }
    stats.budget_s -= steps as f64 * clock.dt;
    // Behind: the debt does not pile up (sim time slows instead).
    stats.budget_s = stats
        .budget_s
        .clamp(0.0, clock.steps_per_capture as f64 * clock.dt);
    if pace.paused || pace.speed.is_none() {
        stats.budget_s = 0.0;
    }
    let warming = queue.as_deref().is_some_and(|q| q.warming_up);
    if (steps > 0 || pace.paused) && !warming {
        pace.step = None;
    }
    *strategy = TimeUpdateStrategy::FixedTimesteps(steps as u32);
    stats.samples.push_back((now, clock.time()));
    while stats.samples.front().is_some_and(|(t, _)| now - *t > 2.0) {
        stats.samples.pop_front();
    }
}

/// Paces sim time in the window and the page (see [`Pace`]).
pub struct PacePlugin {
    /// Whether the wall clock sets [`WallDelta`] (tests set it themselves).
    pub wall_clock: bool,
}

impl Plugin for PacePlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<Pace>()
            .init_resource::<PaceStats>()
            .init_resource::<WallDelta>()
            .insert_resource(TimeUpdateStrategy::FixedTimesteps(0))
            // Before the clock advances, so that the frame pairs the last update's render world
            // read back count in this update's steps.
            .add_systems(First, pace_sim.before(bevy::time::TimeSystems));
        if self.wall_clock {
            app.add_systems(First, measure_wall.before(pace_sim));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clock(step: u64) -> SimClock {
        let mut c = SimClock::new(1.0 / 120.0, 4);
        c.step = step;
        c
    }

    #[test]
    fn paced_time_stops_at_every_capture_instant_and_steps_when_asked() {
        let mut pace = Pace::default();
        // Owed 10 steps, but the next capture instant is 3 away (step 5 of 4 per capture: 8).
        assert_eq!(steps_for(&pace, 10.0 / 120.0, &clock(5), None), 3);
        // As fast as the machine allows: to the next capture instant, each update.
        pace.speed = None;
        assert_eq!(steps_for(&pace, 0.0, &clock(8), None), 4);
        // Paused: nothing, or one capture period, or one physics step when asked.
        pace.paused = true;
        assert_eq!(steps_for(&pace, 1.0, &clock(8), None), 0);
        pace.step = Some(Step::Capture);
        assert_eq!(steps_for(&pace, 0.0, &clock(8), None), 4);
        assert_eq!(steps_for(&pace, 0.0, &clock(9), None), 3);
        pace.step = Some(Step::Physics);
        assert_eq!(steps_for(&pace, 0.0, &clock(9), None), 1);
        // Real time: as owed, past capture instants (those skipped).
        let pace = Pace {
            real_time: true,
            ..Pace::default()
        };
        assert_eq!(steps_for(&pace, 10.0 / 120.0, &clock(5), None), 10);
    }

    #[test]
    fn warming_cameras_hold_time_short_of_the_first_capture_instant() {
        let mut warming = CaptureQueue::default();
        warming.warming_up = true;
        let mut pace = Pace {
            speed: None,
            ..Pace::default()
        };
        // As fast as possible: up to the step before the first capture instant (4), not onto it.
        assert_eq!(steps_for(&pace, 0.0, &clock(0), Some(&warming)), 3);
        assert_eq!(steps_for(&pace, 0.0, &clock(3), Some(&warming)), 0);
        assert_eq!(steps_for(&pace, 0.0, &clock(3), None), 1);
        // Paused, a step waits for the cameras whole.
        pace.paused = true;
        pace.step = Some(Step::Capture);
        assert_eq!(steps_for(&pace, 0.0, &clock(0), Some(&warming)), 0);
        assert_eq!(steps_for(&pace, 0.0, &clock(0), None), 4);
    }
}
