//! Golden-trace harness: the bas-embedded controller on a Cortex-M under QEMU.
//!
//! The controller is fixed point, or with the feature `arith-f32` bas-embedded's f32
//! controller (`thumbv7em-none-eabihf`, QEMU's mps2-an386: a Cortex-M4F, whose FPU
//! cortex-m-rt enables before `main`); `build.rs` names the type (`FwController`).
//!
//! The policy blob is embedded at build time (`BAS_POLICY`, see `build.rs`). The states of
//! the trace are read one at a time from the host file `trace.bin` through semihosting (so
//! the trace takes no flash and the firmware is the same for any trace). For every state the
//! firmware decides, drives a PWM channel through embedded-hal's `SetDutyCycle`, and prints
//! one line with the codes, the duty cycle and the SysTick ticks the decision took. Under
//! `qemu-system-arm -icount shift=10` SysTick counts executed instructions (about 12.8 ticks
//! each on lm3s6965evb); the firmware times two spin loops of known length so that the host
//! can turn ticks into instructions. Instructions, not cycles.
//!
//! Output (one record per line, numbers in hexadecimal):
//! ```text
//! cal <ticks empty window> <ticks short spin> <ticks long spin> <instructions long - short>
//! load <ticks of Controller::load>
//! d <code>... <duty of dimension 0> <ticks>       one per state of the trace
//! mem <stack bytes, whole run> <stack bytes, decisions only>
//! end <decisions>
//! ```
//! A failure prints `err <what>` and exits QEMU with status 1; `what` is one word (flash is
//! scarce): `load` (the blob, or its tables, do not load), `dims`, `open`
//! (no `trace.bin`), `header`, `width` (the trace's state length is not the policy's),
//! `truncated`, `decide` (a state was refused).
//!
//! Panic-freedom: unless the `semihosting-panic` feature is on, the panic handler calls a
//! function that does not exist, so a release build links only if no panic path survives.
#![no_std]
#![no_main]

use core::arch::asm;
use core::hint::black_box;

use bas_embedded::pwm::PwmChannel;
use bas_embedded::{Action, Error};
use cortex_m::peripheral::{syst::SystClkSource, SYST};
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hio, nr, syscall};
use fixed::types::I16F16;

mod sim_pwm;

/// Bytes with 4-byte alignment (the blob in flash).
#[repr(C, align(4))]
pub struct Aligned<T: ?Sized>(pub T);

mod policy {
    include!(concat!(env!("OUT_DIR"), "/policy.rs"));
}
use policy::{FwController, BLOB, DIMS, STATE_LEN};

/// The device part of the vector table: one entry (cortex-m-rt wants at least one; no
/// interrupt is enabled), instead of the 240 default entries (saves 956 bytes of flash).
#[link_section = ".vector_table.interrupts"]
#[no_mangle]
#[used]
pub static __INTERRUPTS: [unsafe extern "C" fn(); 1] = [unused_interrupt];

/// The handler of the one device vector: never enabled.
unsafe extern "C" fn unused_interrupt() {
    loop {
        cortex_m::asm::nop();
    }
}

/// Spin-loop lengths of the calibration (2 instructions per iteration).
const CAL_SHORT: u32 = 1_000;
const CAL_LONG: u32 = 51_000;
/// Painted stack value (cortex-m-rt's `paint-stack`).
const PAINT: u32 = 0xCCCC_CCCC;

extern "C" {
    static _stack_start: u32;
    static _stack_end: u32;
}

/// The controller lives in static RAM (its size is part of `static_ram_bytes`); its tables
/// stay in the blob, in flash.
static mut CONTROLLER: FwController = FwController::new();

/// Load the embedded blob into [`CONTROLLER`] (once, at start-up).
#[inline(never)]
fn load() -> Option<&'static FwController> {
    // SAFETY: called once, before any other reference to CONTROLLER exists.
    let controller = unsafe { &mut *core::ptr::addr_of_mut!(CONTROLLER) };
    // In place: no copy of the policy on the stack.
    controller.load(black_box(&BLOB.0[..])).ok()?;
    Some(controller)
}

/// `n` iterations of a two-instruction loop (`subs`, `bne`); n ≥ 1.
#[inline(never)]
fn spin(n: u32) {
    // SAFETY: register-only loop.
    unsafe {
        asm!("1:", "subs {0}, #1", "bne 1b", inout(reg) n => _, options(nomem, nostack));
    }
}

#[inline(always)]
fn ticks() -> u32 {
    SYST::get_current()
}

#[inline(always)]
fn elapsed(t0: u32, t1: u32) -> u32 {
    t0.wrapping_sub(t1) & 0x00FF_FFFF
}

/// One decision, not inlined so that the timed window holds exactly the call.
#[inline(never)]
fn decide(controller: &FwController, state: &[I16F16; STATE_LEN]) -> Result<Action<DIMS>, Error> {
    controller.decide(state)
}

/// A line of output built without `core::fmt`.
struct Line {
    buf: [u8; 64],
    len: usize,
}

impl Line {
    fn new() -> Self {
        Line {
            buf: [0; 64],
            len: 0,
        }
    }
    /// Start a new line with `tag`.
    fn start(&mut self, tag: &[u8]) -> &mut Self {
        self.len = 0;
        self.bytes(tag);
        self
    }
    fn bytes(&mut self, b: &[u8]) {
        for &c in b {
            if let Some(slot) = self.buf.get_mut(self.len) {
                *slot = c;
                self.len = self.len.wrapping_add(1);
            }
        }
    }
    /// Append ` <x>` as 8 hexadecimal digits (no division: decimal would link a division
    /// routine).
    #[inline(never)]
    fn num(&mut self, x: u32) -> &mut Self {
        self.bytes(b" ");
        for i in (0..8u32).rev() {
            let d = ((x >> (4 * i)) & 0xF) as u8;
            self.bytes(&[if d < 10 { b'0' + d } else { b'a' + d - 10 }]);
        }
        self
    }
    /// End the line and write it to the host.
    #[inline(never)]
    fn send(&mut self, out: &mut hio::HostStream) {
        self.bytes(b"\n");
        let _ = out.write_all(self.buf.get(..self.len).unwrap_or(&[]));
    }
}

#[inline(never)]
fn fail(out: &mut hio::HostStream, what: &[u8]) -> ! {
    let _ = out.write_all(b"err ");
    let _ = out.write_all(what);
    let _ = out.write_all(b"\n");
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::nop();
    }
}

/// Paint the free stack below the caller again (to measure the decisions' peak alone).
#[inline(never)]
fn repaint_below_sp() {
    let sp = cortex_m::register::msp::read() as usize;
    // SAFETY: [_stack_end, sp - 64) is unused stack: nothing lives below the stack pointer
    // (no interrupts are enabled), and 64 bytes stay clear of this function's own frame.
    unsafe {
        let mut p = core::ptr::addr_of!(_stack_end) as usize;
        while p.wrapping_add(64) < sp {
            core::ptr::write_volatile(p as *mut u32, PAINT);
            p = p.wrapping_add(4);
        }
    }
}

/// Bytes of stack used so far: from the top down to the lowest unpainted word.
fn stack_used() -> u32 {
    // SAFETY: reads of RAM between the linker's stack bounds.
    unsafe {
        let top = core::ptr::addr_of!(_stack_start) as usize;
        let mut p = core::ptr::addr_of!(_stack_end) as usize;
        while p < top && core::ptr::read_volatile(p as *const u32) == PAINT {
            p = p.wrapping_add(4);
        }
        top.wrapping_sub(p) as u32
    }
}

/// Open the host file `trace.bin` (QEMU's working directory) for reading.
fn open_trace() -> Option<usize> {
    let name = b"trace.bin\0";
    // SAFETY: SYS_OPEN with a NUL-terminated name and its length without the NUL.
    let fd = unsafe { syscall!(OPEN, name.as_ptr(), nr::open::R_BINARY, name.len() - 1) } as isize;
    if fd < 0 {
        None
    } else {
        Some(fd as usize)
    }
}

/// Read exactly `buf.len()` bytes; false at the end of the file or on error.
fn read_exact(fd: usize, buf: &mut [u8]) -> bool {
    // SAFETY: SYS_READ into a buffer of the given length; returns the bytes *not* read.
    let left = unsafe { syscall!(READ, fd, buf.as_mut_ptr(), buf.len()) };
    left == 0
}

#[entry]
fn main() -> ! {
    let Ok(mut out) = hio::hstdout() else {
        debug::exit(debug::EXIT_FAILURE);
        loop {
            cortex_m::asm::nop();
        }
    };
    // SAFETY: the only owner of the core peripherals (no other code takes them).
    let mut syst = unsafe { cortex_m::Peripherals::steal() }.SYST;
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(0x00FF_FFFF);
    syst.clear_current();
    syst.enable_counter();

    // Calibration: ticks of an empty window and of two spin loops.
    let t0 = ticks();
    let t1 = ticks();
    let empty = elapsed(t0, t1);
    let t0 = ticks();
    spin(black_box(CAL_SHORT));
    let t1 = ticks();
    let short = elapsed(t0, t1);
    let t0 = ticks();
    spin(black_box(CAL_LONG));
    let t1 = ticks();
    let long = elapsed(t0, t1);
    let mut line = Line::new();
    line.start(b"cal")
        .num(empty)
        .num(short)
        .num(long)
        .num(2 * (CAL_LONG - CAL_SHORT))
        .send(&mut out);

    // Load the blob (CRC, capacities, decode, validation) into static RAM.
    let t0 = ticks();
    let loaded = load();
    let t1 = ticks();
    let Some(controller) = loaded else {
        fail(&mut out, b"load")
    };
    line.start(b"load").num(elapsed(t0, t1)).send(&mut out);
    let Some(dim0) = controller.action_space().dims.first().copied() else {
        fail(&mut out, b"dims")
    };
    let mut pwm = PwmChannel::new(sim_pwm::SimPwm::new(), &dim0);

    let Some(fd) = open_trace() else {
        fail(&mut out, b"open")
    };
    let mut head = [0u8; 8];
    if !read_exact(fd, &mut head) {
        fail(&mut out, b"header");
    }
    let count = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
    let width = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
    if width as usize != STATE_LEN {
        fail(&mut out, b"width");
    }

    // Stack high-water mark of start-up and loading (reset paint), then paint again.
    let load_stack = stack_used();
    repaint_below_sp();
    let mut raw = [0u8; 4 * STATE_LEN];
    let mut done = 0u32;
    while done < count {
        if !read_exact(fd, &mut raw) {
            fail(&mut out, b"truncated");
        }
        let mut state = [I16F16::ZERO; STATE_LEN];
        for (x, b) in state.iter_mut().zip(raw.chunks_exact(4)) {
            let w = <[u8; 4]>::try_from(b).unwrap_or_default();
            *x = I16F16::from_bits(i32::from_le_bytes(w));
        }
        let state = black_box(state);
        let t0 = ticks();
        let action = decide(controller, &state);
        let t1 = ticks();
        let spent = elapsed(t0, t1);
        let Ok(action) = action else {
            fail(&mut out, b"decide")
        };
        let code0 = action.codes.first().copied().unwrap_or(0);
        let duty = pwm.set(code0).unwrap_or(0);
        line.start(b"d");
        for c in &action.codes {
            line.num(u32::from(*c));
        }
        line.num(u32::from(duty)).num(spent).send(&mut out);
        done = done.wrapping_add(1);
    }
    let decide_stack = stack_used();
    line.start(b"mem")
        .num(decide_stack.max(load_stack))
        .num(decide_stack)
        .send(&mut out);
    line.start(b"end").num(done).send(&mut out);
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::nop();
    }
}

#[cfg(not(feature = "semihosting-panic"))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    extern "C" {
        /// Deliberately undefined: linking fails if any panic path survives optimisation.
        fn bas_firmware_panic_path_survived_optimisation() -> !;
    }
    // SAFETY: never linked; the link fails instead.
    unsafe { bas_firmware_panic_path_survived_optimisation() }
}

#[cfg(feature = "semihosting-panic")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    if let Ok(mut out) = hio::hstdout() {
        let _ = out.write_all(b"err panic\n");
    }
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::nop();
    }
}
