//! A PWM channel for the QEMU boards, which have no timer model worth driving: the duty
//! cycle goes to a volatile cell, as it would go to a compare register.
use core::convert::Infallible;
use core::sync::atomic::{AtomicU16, Ordering};

use embedded_hal::pwm::{ErrorType, SetDutyCycle};

/// The "compare register".
static COMPARE: AtomicU16 = AtomicU16::new(0);

/// A 12-bit PWM channel (period 4000 counts, e.g. 20 kHz from an 80 MHz timer clock).
pub struct SimPwm;

impl SimPwm {
    /// The channel.
    pub fn new() -> Self {
        SimPwm
    }
}

impl ErrorType for SimPwm {
    type Error = Infallible;
}

impl SetDutyCycle for SimPwm {
    fn max_duty_cycle(&self) -> u16 {
        4000
    }
    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Self::Error> {
        COMPARE.store(duty, Ordering::Relaxed);
        Ok(())
    }
}
