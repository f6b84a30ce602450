"""The log reader's C parser's Eisel-Lemire path (hpsctl/log/_reader.c's eisel_lemire): float()'s bits, always.

A repr's 16 or 17 digits are past Clinger's exact 2**53, so the kernel multiplies the digits by 5**q's first 128
bits and takes the double where the product proves it, leaving the slow, exact conversion the rest. Its table
is recomputed here from exact integers, and its results are held to float() where they are hardest: 17- to
19-digit mantissas, texts next to and on the halfway points between doubles, the table's edges and past them."""

from __future__ import annotations

import math
import random
import struct
from decimal import Decimal
from fractions import Fraction

import pytest

from hpsctl.log import reader
from hpsctl.log.reader import CHUNK_LINES
from tests.log.test_reader_kernel import _chunk_floats

needs_parser = pytest.mark.skipif(reader._compiled is None, reason="the log reader's C parser is not built here")


def _truncated_pow5(q: int) -> int:
    """5**q's first 128 bits, the top one set, the rest cut off (not rounded)."""
    p: int = 5 ** abs(q)
    if q >= 0:
        shift = 128 - p.bit_length()
        return p << shift if shift >= 0 else p >> -shift
    # p = 5**-q is never a power of two: 2**(127 + its length) / p lies within 2**127..2**128
    return (1 << (127 + p.bit_length())) // p


@needs_parser
def test_its_powers_of_five_are_the_exact_ones_truncated() -> None:
    """Every entry of the table is 5**q cut to 128 bits, and the table holds every q a log's repr needs."""
    assert reader._compiled is not None
    entries = {q: reader._compiled._pow5_entry(q) for q in range(-400, 400)}
    held = [q for q, e in entries.items() if e is not None]
    if not held:
        pytest.skip("no 128-bit product in this build: the slow path reads every long number")
    assert held == list(range(held[0], held[-1] + 1))
    assert held[0] <= -27 and held[-1] >= 0  # 0.0001234... to 1e16 written as 17 digits
    for q in held:
        hi, lo = entries[q]
        assert (hi << 64 | lo) == _truncated_pow5(q), q


def _bits_match(texts: list[str]) -> None:
    for start in range(0, len(texts), CHUNK_LINES):
        part = texts[start:start + CHUNK_LINES]
        got = [struct.pack("<d", x) for x in _chunk_floats(part)]
        want = [struct.pack("<d", float(t)) for t in part]
        wrong = [t for t, g, w in zip(part, got, want, strict=True) if g != w]
        assert not wrong, wrong[:5]


def _midpoint(x: float) -> Fraction:
    """The exact point halfway from x to the next double up."""
    return (Fraction(x) + Fraction(math.nextafter(x, math.inf))) / 2


def _digits(value: Fraction, n: int, *, rounding: str) -> str:
    """value's first n significant digits, cut or rounded, as a decimal text with an exponent."""
    exponent = math.floor(math.log10(value)) - n + 1
    scaled = value / Fraction(10) ** exponent
    w = math.floor(scaled) if rounding == "down" else math.ceil(scaled) if rounding == "up" else round(scaled)
    return f"{w}e{exponent}"


@needs_parser
def test_near_and_on_halfway_points_it_gives_floats_bits() -> None:
    """A midpoint between two doubles, cut or rounded to 17, 18 or 19 digits, lies just below or above it: the
    rounding bit hangs on the product's last bits. Midpoints a uint64 holds exactly are ties float() rounds to
    even, which the product alone cannot tell from a number just past them."""
    rng = random.Random(31)
    texts = []
    for _ in range(3000):
        x = rng.uniform(1, 10) * 10.0 ** rng.randint(-30, 30)
        middle = _midpoint(x)
        for n in (17, 18, 19):
            texts += [_digits(middle, n, rounding=r) for r in ("down", "up", "nearest")]
    for k in range(-4, 12):  # doubles of 2**(52-k)..2**(53-k): their midpoints have k decimals, or are integers
        for _ in range(300):
            x = float(rng.randrange(2**52, 2**53)) * 2.0**-k
            middle = _midpoint(x)
            assert middle * 10**max(k + 1, 0) % 1 == 0
            texts.append(str(Decimal(middle.numerator) / Decimal(middle.denominator)))
            texts.append("-" + texts[-1])
    texts += ["9007199254740993", "9007199254740995", "18014398509481989", "18446744073709550592",
              "4503599627370497.5", "2251799813685248.25", "2251799813685248.75", "1125899906842624.125"]
    _bits_match(texts)


@needs_parser
def test_long_mantissas_across_the_tables_range_give_floats_bits() -> None:
    """Reprs of random doubles of every size, and 15- to 20-digit mantissas at every power of ten near the
    table's ends (past them, and past a uint64, the slow path takes them)."""
    rng = random.Random(1225)
    doubles = [struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] for _ in range(3000)]
    texts = [repr(x) for x in doubles if math.isfinite(x)]
    texts += [repr(rng.uniform(-10, 10) * 10.0 ** rng.randint(-40, 40)) for _ in range(6000)]
    for _ in range(6000):
        digits = rng.choice((15, 16, 17, 18, 19, 20))
        w = rng.randrange(10 ** (digits - 1), 10**digits)
        sign = rng.choice(("", "-"))
        texts.append(f"{sign}{w}e{rng.randint(-60, 40)}")
    texts += ["18446744073709551615", "18446744073709551616", "18446744073709551615e-32", "1844674407370955161e32",
              "1.2345678901234567e-33", "1.2345678901234567e-32", "9.999999999999999e32", "1e32", "1e-32",
              "2.2250738585072011e-308", "4.9e-324", "1.7976931348623157e308", "-0.0", "-0e-30", "0.0e30",
              "-1.2345678901234567e-05", "0.00012345678901234567", "12345678901234567.0"]
    _bits_match(texts)
