//! Sim time, and the one rule for when the cameras capture.

use bevy::prelude::*;

/// Sim time, counted in fixed physics steps so that it is exact and the same on every run.
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct SimClock {
    /// Physics steps completed.
    pub step: u64,
    /// Length of one step (s).
    pub dt: f64,
    /// Steps between two captured frame pairs.
    pub steps_per_capture: u64,
}

impl SimClock {
    /// A clock at step 0.
    pub fn new(dt: f64, steps_per_capture: u64) -> Self {
        Self {
            step: 0,
            dt,
            steps_per_capture: steps_per_capture.max(1),
        }
    }

    /// Sim time (s) at the end of the current step.
    pub fn time(&self) -> f64 {
        self.step as f64 * self.dt
    }

    /// Whether the current step ends on a capture instant: a row is recorded and, once the update
    /// has done its physics steps, a frame pair is rendered of that instant.
    pub fn is_capture_step(&self) -> bool {
        self.step.is_multiple_of(self.steps_per_capture)
    }

    /// Physics steps from now to the next capture instant (1 to `steps_per_capture`).
    pub fn steps_to_capture(&self) -> u64 {
        self.steps_per_capture - self.step % self.steps_per_capture
    }

    /// Whether the next step ends on a capture instant.
    pub fn next_is_capture_step(&self) -> bool {
        (self.step + 1).is_multiple_of(self.steps_per_capture)
    }

    /// The number of capture instants passed so far: the capture period the clock is in. The
    /// cameras render whenever it has grown since their last frame pair.
    pub fn capture_index(&self) -> u64 {
        self.step / self.steps_per_capture
    }

    /// Seconds between two capture instants: the frame pair period, the control period.
    pub fn capture_period(&self) -> f64 {
        self.dt * self.steps_per_capture as f64
    }

    /// The step at whose Capture stage the frame pair of capture step `step` is handed on to the
    /// pipeline: two capture periods and a step later, when its readback comes back in steady
    /// state (it is rendered in the update of its instant and read back two renders later). The
    /// same on every machine: a front end that has it back sooner holds it, one that has not
    /// waits for it (the headless stepper renders without advancing sim time).
    pub fn handover_step(&self, step: u64) -> u64 {
        step + 2 * self.steps_per_capture + 1
    }

    /// Whether the frame pair of the capture instant `time` (s) has been handed on by now: its
    /// estimate, if any comes, is filed with its row.
    pub fn is_handed_over(&self, time: f64) -> bool {
        self.handover_step((time / self.dt).round() as u64) <= self.step
    }
}
