"""The session nonce, as the firmware builds it (firmware/hps_link/hps_nonce.cpp; docs/protocol.md,
"Authentication"): a boot counter that only grows, and, when the crypto chip gives them, 16 random bits.
Without random bits the nonce is a bijection of the count, so it never repeats on a board; with them,
the bits sit above the count's low 16, so 65 536 consecutive boots never repeat either."""

from __future__ import annotations

__all__ = ["mix32", "session_nonce"]

_MASK = 0xFFFFFFFF


def mix32(x: int) -> int:
    """MurmurHash3's finaliser: a bijection on 32-bit words."""
    x &= _MASK
    x ^= x >> 16
    x = (x * 0x85EBCA6B) & _MASK
    x ^= x >> 13
    x = (x * 0xC2B2AE35) & _MASK
    x ^= x >> 16
    return x


def session_nonce(boot_count: int, salt: int, random16: int | None) -> int:
    """The nonce of boot `boot_count` (1, 2, ...); `random16` is None when the crypto chip gave none."""
    if random16 is None:
        return mix32((boot_count ^ salt) & _MASK)
    return ((random16 & 0xFFFF) << 16) | ((boot_count + salt) & 0xFFFF)
