"""MAVLink 2 message signing shared by salvo's MAVLink endpoints: key files and a signature check.

Key file (`--signing-key FILE`), tried in this order:

* exactly 32 bytes that are not all printable ASCII: the raw secret;
* 64 hex digits (surrounding whitespace ignored): the secret in hex;
* otherwise one line of ASCII text (surrounding whitespace, e.g. the newline, stripped): a
  passphrase, hashed with SHA-256 as MAVProxy's ``signing setup PASSPHRASE`` does, so both
  ends set up from the same passphrase agree.

A 32-character printable passphrase is therefore read as a passphrase, never as a raw key.
(These are the rules of `mavlink_bridge.signing` too; both read the same files alike.)

Timestamps (MAVLink 2 signing spec): a signed frame carries a link id and a 48-bit timestamp
in 10 µs units since 2015-01-01 00:00 UTC. A receiver keeps the newest timestamp per stream
(link id, system id, component id) and drops a frame whose timestamp does not increase (a
replay); a new stream is accepted when it is at most one minute behind the receiver's own
timestamp. pymavlink's own `check_signature` records a frame's timestamp before it verifies
the signature, so one forged frame with a far-future timestamp would silence the genuine
stream; `install_checker` replaces it with the spec's order (signature first) and counts.
"""

from __future__ import annotations

import hashlib
import string
import time
from dataclasses import dataclass
from pathlib import Path

from salvo.errors import SalvoError

KEY_BYTES = 32
#: Signing timestamps count 10 µs units from this Unix time (2015-01-01 00:00:00 UTC).
EPOCH_UNIX_S = 1420070400
#: A new stream may be this far behind the receiver's timestamp [10 µs units] (one minute).
NEW_STREAM_WINDOW = 6000 * 1000
#: link id (1) + timestamp (6) + signature (6) bytes at the end of a signed frame.
SIGNATURE_BLOCK = 13
_PRINTABLE = frozenset(string.printable.encode())


class SigningKeyError(SalvoError):
    """A signing key file is missing, unreadable or holds no usable key; names the file."""


def passphrase_to_key(passphrase: str) -> bytes:
    """32-byte secret from a passphrase: SHA-256 of its ASCII bytes (MAVProxy's rule)."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def parse_signing_key(data: bytes, *, source: str = "<key>") -> bytes:
    """Key file contents → 32-byte secret (raw, hex or passphrase; see module docstring)."""
    if len(data) == KEY_BYTES and not set(data) <= _PRINTABLE:
        return bytes(data)
    try:
        text = data.decode("ascii").strip()
    except UnicodeDecodeError:
        raise SigningKeyError(f"{source}: not a signing key: {len(data)} bytes, neither a raw "
                              f"{KEY_BYTES}-byte key, 64 hex digits nor an ASCII passphrase") \
            from None
    if len(text) == 2 * KEY_BYTES and all(c in string.hexdigits for c in text):
        return bytes.fromhex(text)
    if not text:
        raise SigningKeyError(f"{source}: empty signing key file")
    if "\n" in text or "\r" in text:
        raise SigningKeyError(f"{source}: a passphrase key file holds one line")
    return passphrase_to_key(text)


def load_signing_key(path: str | Path) -> bytes:
    """Read a signing key file → 32-byte secret; SigningKeyError naming the file."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{path}: cannot read signing key: {exc.strerror or exc}") \
            from None
    return parse_signing_key(data, source=str(path))


def signing_timestamp(unix_s: float | None = None) -> int:
    """Signing timestamp of a Unix time (default now) [10 µs units since 2015-01-01]."""
    now = time.time() if unix_s is None else unix_s
    return int((max(now, EPOCH_UNIX_S) - EPOCH_UNIX_S) * 100_000)


@dataclass
class SigningStats:
    """Incoming signed frames by outcome of `install_checker`'s check."""

    good: int = 0
    bad_signature: int = 0
    replayed: int = 0
    old_stream: int = 0

    @property
    def rejected(self) -> int:
        """Signed frames dropped."""
        return self.bad_signature + self.replayed + self.old_stream


def install_checker(mav, stats: SigningStats) -> None:
    """Replace pymavlink's `check_signature` on the MAVLink object `mav` by one that verifies
    the signature before it looks at (and records) the stream's timestamp."""

    def check_signature(msgbuf, src_system, src_component) -> bool:
        signing = mav.signing
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            stats.bad_signature += 1
            return False
        link_id = msgbuf[-SIGNATURE_BLOCK]
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        key = (link_id, src_system, src_component)
        last = signing.stream_timestamps.get(key)
        if last is not None and timestamp <= last:
            stats.replayed += 1
            return False
        if last is None and timestamp + NEW_STREAM_WINDOW < signing.timestamp:
            stats.old_stream += 1
            return False
        signing.stream_timestamps[key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        stats.good += 1
        return True

    mav.check_signature = check_signature
