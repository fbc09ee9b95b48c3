//! The rig around the controller, the same on every board (one file, `boards/rig.rs`, that
//! every board crate includes as its module `rig`): the embedded blob and the controller in
//! a `static`, the anti-phase PWM pair, the sensors' calibration, the pendulum's episodes
//! and reward, and one log line per control step in the CSV columns `bas-train train --data`
//! reads.
//!
//! Every control step the board reads the two ADC channels, [`Rig::state`] turns them into
//! the plant's state (θ in rad, θ̇ in rad/s: the pendulum's, in `bas-train inspect`'s order),
//! [`Rig::observe`] closes the transition the previous step opened (logged as one CSV row)
//! and says whether to decide, and after a decision [`Rig::decided`] opens the next one.
//! An episode runs from the moment the pendulum is held upright and still until it falls
//! (|θ| > π/2, the terminal row) or [`HORIZON`] steps pass; between episodes the motor
//! driver is disabled.

// Without the `defmt` log nothing reads the transitions and the CSV header.
#![cfg_attr(not(feature = "defmt"), allow(dead_code))]

use bas_embedded::{num::input_from_f32, Dimension};
use embedded_hal::pwm::{ErrorType, SetDutyCycle};
use fixed::types::I16F16;

/// Bytes with 4-byte alignment (the blob in flash).
#[repr(C, align(4))]
pub struct Aligned<T: ?Sized>(pub T);

/// The embedded blob and the controller type sized for it (written by `boards/build.rs`).
mod policy {
    include!(concat!(env!("OUT_DIR"), "/policy.rs"));
}
pub use policy::PERIOD_MS;
use policy::{BoardController, BLOB, DIMS, STATE_LEN};

const _: () = assert!(
    STATE_LEN == READINGS && DIMS == 1,
    "this board reads two sensors and drives one PWM output: a blob of 2 state variables and \
     1 action dimension (the pendulum's); adapt boards/rig.rs and src/main.rs for another plant"
);

/// The controller, in static RAM; its tables stay in the blob, in flash.
static mut CONTROLLER: BoardController = BoardController::new();

/// Load the embedded blob into [`CONTROLLER`] (once, at start-up).
pub fn load() -> Result<&'static BoardController, bas_embedded::Error> {
    // SAFETY: called once, before any other reference to CONTROLLER exists.
    let controller = unsafe { &mut *core::ptr::addr_of_mut!(CONTROLLER) };
    controller.load(&BLOB.0[..])?;
    Ok(controller)
}

/// Two PWM outputs driven as one, the second inverted in hardware (the blue pill's CH2
/// polarity, the Pico's channel B), so that writing the same compare value to both gives
/// IN1 and its complement (locked anti-phase).
pub struct AntiPhase<A, B> {
    /// The first output (IN1 of the H-bridge).
    pub in1: A,
    /// The inverted one (IN2).
    pub in2: B,
}

impl<A: ErrorType, B> ErrorType for AntiPhase<A, B> {
    type Error = A::Error;
}

impl<A, B> SetDutyCycle for AntiPhase<A, B>
where
    A: SetDutyCycle,
    B: SetDutyCycle<Error = A::Error>,
{
    fn max_duty_cycle(&self) -> u16 {
        self.in1.max_duty_cycle()
    }
    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Self::Error> {
        self.in1.set_duty_cycle(duty)?;
        self.in2.set_duty_cycle(duty)
    }
}

/// Readings per control step: θ \[rad\], θ̇ \[rad/s\].
pub const READINGS: usize = 2;

/// A linear sensor on a 12-bit ADC: `value = (counts - zero) · per_count`, in the plant's units.
#[derive(Clone, Copy, Debug)]
pub struct Linear {
    /// Counts at value 0.
    pub zero: f32,
    /// Plant units per count.
    pub per_count: f32,
}

impl Linear {
    /// The value of a reading of `counts`.
    pub fn value(&self, counts: u16) -> f32 {
        (f32::from(counts) - self.zero) * self.per_count
    }
}

/// Mid-scale of a 12-bit ADC (1.65 V of 3.3 V).
const MID_SCALE: f32 = 2048.0;

/// θ: a single-turn potentiometer (300° of travel across 3.3 V) on the pivot, set so that
/// upright reads mid-scale: 300° = 5.236 rad over 4096 counts. Calibrate: read the counts
/// upright (`zero`) and at a known angle.
pub const ANGLE: Linear = Linear {
    zero: MID_SCALE,
    per_count: 5.235_988 / 4096.0,
};

/// θ̇: an analog rate sensor (gyro or tachogenerator) of ±300 °/s over 0 to 3.3 V, zero rate
/// at mid-scale: 10.472 rad/s over 4096 counts.
pub const RATE: Linear = Linear {
    zero: MID_SCALE,
    per_count: 10.471_976 / 4096.0,
};

/// Without a rate sensor: θ̇ as the backward difference of θ over the control period (it lags
/// by half a period; a rate sensor, or θ sampled faster and filtered, is better).
pub const VELOCITY_FROM_ANGLE: bool = false;

/// |θ| beyond this: the pendulum fell, the episode's terminal step \[rad\].
pub const THETA_LIMIT: f32 = core::f32::consts::FRAC_PI_2;

/// An episode starts once |θ| and |θ̇| are both within this (the trainer's start
/// distribution: θ, θ̇ uniform on ±0.2).
pub const START_WINDOW: f32 = 0.2;

/// Steps of an episode (the trainer's horizon: 3000 steps of 0.1 s); the next step starts
/// the next episode without stopping.
pub const HORIZON: u32 = 3000;

/// The CSV header of the log (`bas-train sample`'s columns, then the code and the duty
/// written, which `bas-train train --data` ignores).
pub const CSV_HEADER: &str =
    "episode,step,theta,theta_dot,force,reward,next_theta,next_theta_dot,terminal,code,duty";

/// The reward of a step that chose `force` out of ±`max` and led to a state that is
/// `terminal` or not: bas-train's pendulum's, `1 - (u / max)²`, and 0 when it fell.
pub fn reward(force: f32, max: f32, terminal: bool) -> f32 {
    if terminal || max <= 0.0 {
        0.0
    } else {
        let r = force / max;
        1.0 - r * r
    }
}

/// The physical value of `code` of `dim` (in f32: `Dimension::value` is f64, which would
/// link soft double arithmetic).
pub fn value(dim: &Dimension, code: u16) -> f32 {
    let max_code = f32::from(dim.max_code().max(1));
    dim.min + (dim.max - dim.min) * (f32::from(code) / max_code)
}

/// The controller's input: the state in I16F16 (saturating; NaN reads as 0).
pub fn readings(state: &[f32; READINGS]) -> [I16F16; READINGS] {
    state.map(input_from_f32)
}

/// A decision: the state it was made in and what was written.
#[derive(Clone, Copy, Debug)]
pub struct Decision {
    /// The state decided in.
    pub state: [f32; READINGS],
    /// The code of action dimension 0.
    pub code: u16,
    /// Its physical value.
    pub force: f32,
    /// The duty written to the timer.
    pub duty: u16,
}

/// One transition: a CSV row of the log.
#[derive(Clone, Copy, Debug)]
pub struct Transition {
    /// Episode number (from 0).
    pub episode: u32,
    /// Step within the episode (from 0).
    pub step: u32,
    /// The decision that opened it.
    pub decision: Decision,
    /// Its reward.
    pub reward: f32,
    /// The state it led to.
    pub next: [f32; READINGS],
    /// The pendulum fell.
    pub terminal: bool,
}

impl Transition {
    /// Log the transition as one CSV row (see [`CSV_HEADER`]).
    pub fn log(&self) {
        #[cfg(feature = "defmt")]
        defmt::println!(
            "{=u32},{=u32},{=f32},{=f32},{=f32},{=f32},{=f32},{=f32},{=u8},{=u16},{=u16}",
            self.episode,
            self.step,
            self.decision.state[0],
            self.decision.state[1],
            self.decision.force,
            self.reward,
            self.next[0],
            self.next[1],
            u8::from(self.terminal),
            self.decision.code,
            self.decision.duty
        );
    }
}

/// The rig's episode bookkeeping.
#[derive(Debug, Default)]
pub struct Rig {
    last_angle: Option<f32>,
    episode: u32,
    step: u32,
    open: Option<Decision>,
    max_force: f32,
}

impl Rig {
    /// A rig for an action dimension `dim` (its largest magnitude scales the reward).
    pub fn new(dim: &Dimension) -> Self {
        Rig {
            max_force: dim.min.abs().max(dim.max.abs()),
            ..Rig::default()
        }
    }

    /// The state from the ADC counts of the angle and the rate channel, `dt` seconds after
    /// the previous reading.
    pub fn state(&mut self, counts: [u16; READINGS], dt: f32) -> [f32; READINGS] {
        let theta = ANGLE.value(counts[0]);
        let theta_dot = if VELOCITY_FROM_ANGLE {
            self.last_angle.map_or(0.0, |prev| (theta - prev) / dt)
        } else {
            RATE.value(counts[1])
        };
        self.last_angle = Some(theta);
        [theta, theta_dot]
    }

    /// The step's `state`: the transition it closes (to log), and whether to decide now
    /// (false: the pendulum fell, or is waiting to be set upright; disable the driver).
    pub fn observe(&mut self, state: [f32; READINGS]) -> (Option<Transition>, bool) {
        match self.open.take() {
            Some(decision) => {
                let terminal = state[0].abs() > THETA_LIMIT;
                let t = Transition {
                    episode: self.episode,
                    step: self.step,
                    decision,
                    reward: reward(decision.force, self.max_force, terminal),
                    next: state,
                    terminal,
                };
                self.step = self.step.wrapping_add(1);
                if terminal || self.step >= HORIZON {
                    self.episode = self.episode.wrapping_add(1);
                    self.step = 0;
                }
                (Some(t), !terminal)
            }
            None => (
                None,
                state[0].abs() <= START_WINDOW && state[1].abs() <= START_WINDOW,
            ),
        }
    }

    /// A decision was made and written: it opens the next transition.
    pub fn decided(&mut self, decision: Decision) {
        self.open = Some(decision);
    }

    /// No decision this step (the driver is off): the episode, if any, ends unlogged.
    pub fn idle(&mut self) {
        if self.open.take().is_some() {
            self.episode = self.episode.wrapping_add(1);
            self.step = 0;
        }
    }
}
