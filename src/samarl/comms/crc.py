"""CRC-16/CCITT-FALSE, the frame check sequence of every beacon.

Polynomial 0x1021 (x^16 + x^12 + x^5 + 1), initial value 0xFFFF, no input or output reflection,
no final XOR; check value 0x29B1 for the ASCII bytes "123456789" (Williams 1993, "A painless guide
to CRC error detection algorithms"; the CRC RevEng catalogue). Because the polynomial has the
factor (x + 1), it detects every odd number of bit errors, and every error burst of up to 16 bits.
"""

from __future__ import annotations

import binascii

CRC16_INIT = 0xFFFF


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of `data`, MSB first, as a 16-bit integer.

    `binascii.crc_hqx` is this CRC (polynomial 0x1021, MSB first, no reflection, no final XOR)
    with the initial value given; the standard library's C loop, so no table of our own.
    tests/comms/test_crc.py checks it against a bit-by-bit implementation and the catalogue."""
    return binascii.crc_hqx(data, CRC16_INIT)
