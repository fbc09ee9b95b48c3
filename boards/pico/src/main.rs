//! A learned controller on a Raspberry Pi Pico (RP2040, Cortex-M0+), with rp2040-hal: the
//! control loop of a pendulum (or motor) rig.
//!
//! - Every control period (`BAS_PERIOD_MS`, default 100 ms: the pendulum's 0.1 s) the
//!   TIMER's alarm 0 fires at an absolute deadline (no drift: each deadline is the previous
//!   one plus the period).
//! - The readings come in through the 12-bit ADC: θ on ADC0 (GP26), θ̇ on ADC1 (GP27)
//!   (calibration in `rig.rs`).
//! - The controller decides, and action dimension 0's code goes out through
//!   `SetDutyCycle` on PWM slice 0 at 20 kHz: 125 MHz / 20 kHz = 6250 counts, TOP = 6249
//!   (full scale 6250, not a power of two). Channel A (GP16) drives the H-bridge's IN1,
//!   channel B (GP17) the same duty inverted for IN2 (locked anti-phase: 50 % is no force,
//!   code 0 full force one way, the largest code full force the other). GP18 enables the
//!   driver while an episode runs; the LED (GP25) shows it.
//! - With the `defmt` feature (default) every step logs one CSV row over RTT (see `rig.rs`
//!   and the README's "On a real board").
#![no_std]
#![no_main]

use bas_embedded::pwm::PwmChannel;
use embedded_hal::digital::OutputPin;
use rp2040_hal as hal;

use hal::fugit::{ExtU32, MicrosDurationU32};
use hal::timer::Alarm;
use hal::{pac, Clock};

#[cfg(feature = "defmt")]
use defmt_rtt as _;
#[cfg(not(feature = "defmt"))]
use panic_halt as _;
#[cfg(feature = "defmt")]
use panic_probe as _;

#[path = "../../rig.rs"]
mod rig;

/// The second-stage bootloader for the Pico's W25Q080 flash (first 256 bytes of flash).
#[link_section = ".boot2"]
#[used]
pub static BOOT2: [u8; 256] = rp2040_boot2::BOOT_LOADER_W25Q080;

/// The Pico's crystal.
const XTAL_FREQ_HZ: u32 = 12_000_000;

/// PWM frequency at the motor driver.
const PWM_HZ: u32 = 20_000;

use rig::{load, Aligned, AntiPhase, PERIOD_MS};

/// Stop here for good (set-up failed): the driver stays disabled (GP18 low after reset).
fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

#[hal::entry]
fn main() -> ! {
    let Some(mut pac) = pac::Peripherals::take() else {
        halt()
    };
    let mut watchdog = hal::Watchdog::new(pac.WATCHDOG);
    let Ok(clocks) = hal::clocks::init_clocks_and_plls(
        XTAL_FREQ_HZ,
        pac.XOSC,
        pac.CLOCKS,
        pac.PLL_SYS,
        pac.PLL_USB,
        &mut pac.RESETS,
        &mut watchdog,
    ) else {
        halt()
    };
    let sio = hal::Sio::new(pac.SIO);
    let pins = hal::gpio::Pins::new(
        pac.IO_BANK0,
        pac.PADS_BANK0,
        sio.gpio_bank0,
        &mut pac.RESETS,
    );
    let mut enable = pins.gpio18.into_push_pull_output();
    let mut led = pins.gpio25.into_push_pull_output();
    let _ = enable.set_low();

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

    // PWM slice 0 at 20 kHz: TOP + 1 = f_sys / 20 kHz (6250 at 125 MHz).
    let top = clocks.system_clock.freq().to_Hz() / PWM_HZ - 1;
    let mut slices = hal::pwm::Slices::new(pac.PWM, &mut pac.RESETS);
    let slice = &mut slices.pwm0;
    slice.set_div_int(1);
    slice.set_div_frac(0);
    slice.set_top(u16::try_from(top).unwrap_or(u16::MAX - 1));
    slice.channel_a.output_to(pins.gpio16);
    slice.channel_b.output_to(pins.gpio17);
    slice.channel_b.set_inverted();
    slice.enable();
    let mut pwm = PwmChannel::new(
        AntiPhase {
            in1: &mut slice.channel_a,
            in2: &mut slice.channel_b,
        },
        &dim,
    );

    // The readings: θ on ADC0 (GP26), θ̇ on ADC1 (GP27).
    let mut adc = hal::Adc::new(pac.ADC, &mut pac.RESETS);
    let (Ok(mut angle), Ok(mut rate)) = (
        hal::adc::AdcPin::new(pins.gpio26),
        hal::adc::AdcPin::new(pins.gpio27),
    ) else {
        halt()
    };

    // The control tick: alarm 0 at absolute deadlines, PERIOD_MS apart.
    let mut timer = hal::Timer::new(pac.TIMER, &mut pac.RESETS, &clocks);
    let Some(mut alarm) = timer.alarm_0() else {
        halt()
    };
    let period: MicrosDurationU32 = (PERIOD_MS * 1000).micros();
    let dt = PERIOD_MS as f32 / 1000.0;

    #[cfg(feature = "defmt")]
    {
        defmt::println!(
            "# bas-pico: {=usize} readings, force {=f32}..{=f32} in {=u32} codes, PWM top {=u32}, period {=u32} ms",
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
    let mut deadline = timer.get_counter() + period;
    loop {
        if alarm.schedule_at(deadline).is_err() {
            // More than u32::MAX µs away: cannot happen (the deadline is one period ahead).
            deadline = timer.get_counter() + period;
            continue;
        }
        while !alarm.finished() {
            core::hint::spin_loop();
        }
        deadline += period;

        let counts = [
            adc.read(&mut angle).unwrap_or(0),
            adc.read(&mut rate).unwrap_or(0),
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
                let _ = enable.set_high();
                let _ = led.set_high();
                rig.decided(rig::Decision {
                    state,
                    code,
                    force: rig::value(&dim, code),
                    duty,
                });
            }
            None => {
                let _ = enable.set_low();
                let _ = led.set_low();
                rig.idle();
            }
        }
    }
}
