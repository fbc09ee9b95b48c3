//! A learned controller on an STM32F103C8 "blue pill" (Cortex-M3), with stm32f1xx-hal: the
//! control loop of a pendulum (or motor) rig.
//!
//! - Every control period (`BAS_PERIOD_MS`, default 100 ms: the pendulum's 0.1 s) TIM3's
//!   update event fires (a 10 kHz count, auto-reloaded in hardware: no drift).
//! - The readings come in through ADC1: θ on PA4 (IN4), θ̇ on PA5 (IN5) (calibration in
//!   `rig.rs`).
//! - The controller decides, and action dimension 0's code goes out through `SetDutyCycle`
//!   on TIM2 at 20 kHz: 72 MHz / 20 kHz = 3600 counts, ARR = 3599 (full scale 3600, not a
//!   power of two). CH1 (PA0) drives the H-bridge's IN1, CH2 (PA1) the same duty with
//!   inverted polarity for IN2 (locked anti-phase: 50 % is no force, code 0 full force one
//!   way, the largest code full force the other). PB12 enables the driver while an episode
//!   runs; the LED (PC13, active low) shows it.
//! - With the `defmt` feature (default) every step logs one CSV row over RTT (see `rig.rs`
//!   and the README's "On a real board").
#![no_std]
#![no_main]

use bas_embedded::pwm::PwmChannel;
use stm32f1xx_hal::{adc, pac, prelude::*, rcc, timer::Tim2NoRemap};

#[cfg(feature = "defmt")]
use defmt_rtt as _;
#[cfg(not(feature = "defmt"))]
use panic_halt as _;
#[cfg(feature = "defmt")]
use panic_probe as _;

#[path = "../../rig.rs"]
mod rig;

/// PWM frequency at the motor driver.
const PWM_HZ: u32 = 20_000;
/// TIM3's count rate for the control tick (72 MHz / 7200): periods up to 6.5 s.
const TICK_HZ: u32 = 10_000;

use rig::{load, Aligned, AntiPhase, PERIOD_MS};

/// Stop here for good (set-up failed): the driver stays disabled (PB12 is a floating input
/// until set-up drives it low: pull it down on the board).
fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

#[cortex_m_rt::entry]
fn main() -> ! {
    let Some(dp) = pac::Peripherals::take() else {
        halt()
    };
    let mut flash = dp.FLASH.constrain();
    // 8 MHz crystal, PLL to 72 MHz; APB1 36 MHz (its timers at 72 MHz); ADC 12 MHz.
    let mut rcc = dp.RCC.freeze(
        rcc::Config::hse(8.MHz())
            .sysclk(72.MHz())
            .pclk1(36.MHz())
            .adcclk(12.MHz()),
        &mut flash.acr,
    );
    let mut afio = dp.AFIO.constrain(&mut rcc);
    let mut gpioa = dp.GPIOA.split(&mut rcc);
    let mut gpiob = dp.GPIOB.split(&mut rcc);
    let mut gpioc = dp.GPIOC.split(&mut rcc);
    let mut enable = gpiob.pb12.into_push_pull_output(&mut gpiob.crh);
    let mut led = gpioc.pc13.into_push_pull_output(&mut gpioc.crh);
    enable.set_low();
    led.set_high();

    // The blob: CRC, capacities, decode in place, validation.
    let controller = match load() {
        Ok(c) => c,
        Err(_) => {
            // (The build script loaded the same blob on the host: not expected.)
            #[cfg(feature = "defmt")]
            defmt::println!("# bas: the embedded blob does not load");
            halt()
        }
    };
    let Some(dim) = controller.action_space().dims.first().copied() else {
        halt()
    };

    // TIM2 at 20 kHz: ARR + 1 = 72 MHz / 20 kHz = 3600, prescaler 1.
    let in1 = gpioa.pa0.into_alternate_push_pull(&mut gpioa.crl);
    let in2 = gpioa.pa1.into_alternate_push_pull(&mut gpioa.crl);
    let pwm =
        dp.TIM2
            .pwm_hz::<Tim2NoRemap, _, _>((in1, in2), &mut afio.mapr, PWM_HZ.Hz(), &mut rcc);
    let top = u32::from(pwm.get_max_duty()).wrapping_sub(1);
    let (mut in1, mut in2) = pwm.split();
    // SAFETY: one read-modify-write of TIM2's CCER before the outputs are enabled; the HAL
    // writes only the enable bits of this register afterwards.
    unsafe { (*pac::TIM2::ptr()).ccer().modify(|_, w| w.cc2p().set_bit()) };
    in1.enable();
    in2.enable();
    let mut pwm = PwmChannel::new(AntiPhase { in1, in2 }, &dim);

    // The readings: θ on PA4 (ADC1 IN4), θ̇ on PA5 (ADC1 IN5).
    let mut adc1 = adc::Adc::new(dp.ADC1, &mut rcc);
    let mut angle = gpioa.pa4.into_analog(&mut gpioa.crl);
    let mut rate = gpioa.pa5.into_analog(&mut gpioa.crl);

    // The control tick: TIM3's update event every PERIOD_MS.
    let mut tick = dp.TIM3.counter::<TICK_HZ>(&mut rcc);
    if tick
        .start(fugit::TimerDurationU32::<TICK_HZ>::millis(PERIOD_MS))
        .is_err()
    {
        halt()
    }
    let dt = PERIOD_MS as f32 / 1000.0;

    #[cfg(feature = "defmt")]
    {
        defmt::println!(
            "# bas-bluepill: {=usize} readings, force {=f32}..{=f32} in {=u32} codes, PWM ARR {=u32}, period {=u32} ms",
            controller.state_len(),
            dim.min,
            dim.max,
            dim.levels,
            top,
            PERIOD_MS
        );
        defmt::println!("{=str}", rig::CSV_HEADER);
    }
    #[cfg(not(feature = "defmt"))]
    let _ = top;

    let mut rig = rig::Rig::new(&dim);
    loop {
        while tick.wait().is_err() {
            core::hint::spin_loop();
        }

        let counts: [u16; 2] = [
            adc1.read(&mut angle).unwrap_or(0),
            adc1.read(&mut rate).unwrap_or(0),
        ];
        let state = rig.state(counts, dt);
        let (closed, decide) = rig.observe(state);
        if let Some(t) = closed {
            t.log();
        }
        let decision = if decide {
            controller.decide(&rig::readings(&state)).ok()
        } else {
            None
        };
        match decision.and_then(|a| a.codes.first().copied()) {
            Some(code) => {
                let Ok(duty) = pwm.set(code);
                enable.set_high();
                led.set_low();
                rig.decided(rig::Decision {
                    state,
                    code,
                    force: rig::value(&dim, code),
                    duty,
                });
            }
            None => {
                enable.set_low();
                led.set_high();
                rig.idle();
            }
        }
    }
}
