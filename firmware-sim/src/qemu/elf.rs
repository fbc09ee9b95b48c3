//! Flash and static RAM, from the ELF's program headers.

use anyhow::{anyhow, bail, Result};

/// Flash and static RAM of an ELF32 (little endian) from its loadable segments.
pub fn elf_footprint(elf: &[u8]) -> Result<(u64, u64)> {
    let u16_at = |o: usize| -> Result<u64> {
        let b = elf.get(o..o + 2).ok_or_else(|| anyhow!("ELF truncated"))?;
        Ok(u64::from(u16::from_le_bytes([b[0], b[1]])))
    };
    let u32_at = |o: usize| -> Result<u64> {
        let b = elf.get(o..o + 4).ok_or_else(|| anyhow!("ELF truncated"))?;
        Ok(u64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
    };
    if elf.get(0..5) != Some(b"\x7fELF\x01") {
        bail!("not an ELF32 file");
    }
    let phoff = u32_at(0x1C)? as usize;
    let phentsize = u16_at(0x2A)? as usize;
    let phnum = u16_at(0x2C)? as usize;
    let (mut flash, mut ram) = (0, 0);
    for i in 0..phnum {
        let p = phoff + i * phentsize;
        if u32_at(p)? != 1 {
            continue; // not PT_LOAD
        }
        let (vaddr, paddr, filesz, memsz) = (
            u32_at(p + 8)?,
            u32_at(p + 12)?,
            u32_at(p + 16)?,
            u32_at(p + 20)?,
        );
        if paddr < 0x2000_0000 {
            flash += filesz;
        }
        if vaddr >= 0x2000_0000 {
            ram += memsz;
        }
    }
    Ok((flash, ram))
}
