"""MAVLink 2 message signing: key files, and a signature check for pymavlink connections.

Shared by the ground side (mavlink_bridge.link) and the simulated vehicles (sim.link), so both
read a key file alike.

Key file (`--signing-key FILE`), tried in this order:

* exactly 32 bytes that are not all printable ASCII: the raw secret;
* 64 hex digits (surrounding whitespace ignored): the secret in hex;
* otherwise one line of ASCII text (surrounding whitespace, e.g. the newline, stripped): a
  passphrase, hashed with SHA-256 exactly as MAVProxy's ``signing setup PASSPHRASE`` does, so a
  vehicle set up from MAVProxy with that passphrase accepts the frames. (MAVProxy takes the
  passphrase as one command word, so a passphrase shared with it has no spaces.)

A 32-character printable passphrase is therefore read as a passphrase, never as a raw key.

Link ids and timestamps (MAVLink 2 signing spec): every signed frame carries a link id and a
48-bit timestamp in 10 µs units since 2015-01-01 00:00 UTC. A receiver keeps the last
timestamp per stream (link id, system id, component id) and drops any frame whose timestamp
does not increase; a new stream is accepted when it is at most one minute behind the
receiver's own timestamp. Hence:

* outgoing: each bridge `Link` signs with its own link id (`signing_link_id`, default pymavlink's
  per-process counter 0, 1, 2 … in creation order). Its timestamp starts at the wall clock,
  goes up by one per frame, is raised to the newest verified incoming timestamp and, at every
  heartbeat, to the wall clock (as MAVProxy does), so an idle link never falls a minute
  behind. Two ground-station processes talking to the same vehicle at the same time with the
  same source system/component must use different link ids.
* incoming: unsigned frames, frames signed with another key and replayed frames (timestamp
  not newer than the last one of their stream) are dropped. Because duplicates and reordered
  frames fail the timestamp test too, a signed link loses them — the mission protocol's
  retries cover that like any other loss.
* pymavlink's own check records a frame's timestamp before verifying its signature, so one
  forged frame with a far-future timestamp would silence the genuine stream it claims to be.
  `install_checker` replaces it on a connection with a check in the spec's order (signature
  first, then timestamp), and counts what it rejected.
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
        raise SigningKeyError(f"{source}: not a signing key: {len(data)} bytes, neither a "
                              f"raw {KEY_BYTES}-byte key, 64 hex digits nor an ASCII "
                              "passphrase") from None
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
        raise SigningKeyError(f"{path}: cannot read signing key: "
                              f"{exc.strerror or exc}") from None
    return parse_signing_key(data, source=str(path))


def signing_timestamp(unix_s: float | None = None) -> int:
    """Signing timestamp for a Unix time (default now) [10 µs units since 2015-01-01]."""
    now = time.time() if unix_s is None else unix_s
    return int((max(now, EPOCH_UNIX_S) - EPOCH_UNIX_S) * 100_000)


@dataclass
class SigningStats:
    """Incoming frames by signature outcome (the first four counted by `install_checker`)."""

    good: int = 0
    bad_signature: int = 0
    replayed: int = 0
    old_stream: int = 0
    unsigned: int = 0            # dropped: no signature while a key is set
    signed_unverified: int = 0   # accepted unchecked: signed, but this side has no key


def is_signed_frame(frame: bytes) -> bool:
    """True for a MAVLink 2 frame whose header has the 'signed' incompat flag."""
    return len(frame) > 2 and frame[0] == 0xFD and bool(frame[2] & 0x01)


def install_checker(mav, stats: SigningStats) -> None:
    """Replace pymavlink's `check_signature` on the MAVLink object `mav` by one that verifies
    the signature before it looks at (and records) the timestamp."""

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
