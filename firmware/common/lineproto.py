"""Line framing shared by both firmwares (docs/protocols.md): ASCII lines ending in LF.

- a line is at most ``max_bytes`` bytes *including* the LF (and a CR before it):
  the limit is counted on the wire, so it does not depend on how the bytes
  arrive (one at a time or in one chunk);
- a CR before the LF is dropped, empty lines are ignored;
- a longer line is reported once as :data:`OVERFLOW` and discarded up to the
  next LF;
- the motor board's lines carry an NMEA-style checksum: ``<payload>*<CC>``,
  ``CC`` the XOR of the payload's bytes as two hex digits.

MicroPython subset (v1.22+): no typing, no dataclasses, no f-strings.
"""

OVERFLOW = "overflow"   # an item of LineReader.feed's list: an overlong line was discarded
LF = 10
CR = 13


class LineReader:
    def __init__(self, max_bytes):
        self.max_bytes = max_bytes      # including the LF
        self._buf = bytearray()
        self._discarding = False

    def reset(self):
        self._buf = bytearray()
        self._discarding = False

    def feed(self, data):
        """Bytes in any chunking -> a list of complete lines (bytes, no CR/LF) and OVERFLOW items."""
        out = []
        for b in data:
            if b == LF:
                if not self._discarding and len(self._buf):
                    line = bytes(self._buf)
                    if line[-1] == CR:
                        line = line[:-1]
                    if line:
                        out.append(line)
                self._buf = bytearray()
                self._discarding = False
            elif self._discarding:
                continue
            elif len(self._buf) + 1 >= self.max_bytes:   # this byte and the LF would not fit
                self._buf = bytearray()
                self._discarding = True
                out.append(OVERFLOW)
            else:
                self._buf.append(b)
        return out


def checksum(payload):
    """XOR of all bytes of ``payload`` (bytes)."""
    c = 0
    for b in payload:
        c ^= b
    return c


def frame(payload):
    """``payload`` (str) as one checksummed line: ``b"<payload>*CC\\n"``."""
    raw = payload.encode()
    return raw + "*{:02X}\n".format(checksum(raw)).encode()


def unframe(line):
    """A checksummed line (bytes, no LF) -> its payload (str); ``ValueError("checksum")`` when missing or wrong."""
    star = line.rfind(b"*")
    if star < 0 or len(line) - star != 3:
        raise ValueError("checksum")
    payload = line[:star]
    try:
        want = int(line[star + 1:].decode(), 16)
    except (ValueError, UnicodeError):
        raise ValueError("checksum") from None
    if want != checksum(payload):
        raise ValueError("checksum")
    try:
        return payload.decode()
    except UnicodeError:
        raise ValueError("syntax") from None


def parse_int(text):
    """A signed decimal integer (``-12``, ``+3``, ``7``); ``ValueError`` otherwise (no spaces, no floats)."""
    digits = text[1:] if text[:1] in ("+", "-") else text
    if not digits or not digits.isdigit():
        raise ValueError("syntax")
    return int(text)
