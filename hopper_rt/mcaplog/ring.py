"""A single-producer single-consumer ring of fixed-size slots in shared memory.

The producer is the control loop (main process), the consumer the log writer process. The
producer never blocks, never waits and allocates next to nothing: when the ring is full it
drops the record and counts the drop.

Layout (all counters 8-byte aligned, each written by one side only)::

    byte   0  magic b"HRTRING1", u32 slot_size, u32 n_slots        (written at creation)
    byte  64  head: records published so far (u64)                 producer writes
    byte 128  tail: records consumed so far (u64)                  consumer writes
    byte 192  dropped, total (u64)                                 producer writes
    byte 256  dropped per topic id, 32 x u64                       producer writes
    byte 512  n_slots slots of slot_size bytes

    slot:  u32 crc32 of bytes [4, 24 + length) | u16 topic id | u16 payload length |
           u64 stamp (= sequence number + 1) | i64 log time, ns | payload (little-endian)

``head`` and ``tail`` only grow; a record's slot is ``sequence % n_slots`` (``n_slots`` is a
power of two). The ring is full when ``head - tail == n_slots``.

Memory ordering (what this relies on, and why it is enough):

1. The producer writes the whole slot, then stores ``head``; the consumer loads ``head``,
   then reads the slots below it. The counters are stored and loaded through a
   ``memoryview`` cast to ``"Q"``: CPython does each as one aligned 8-byte ``memcpy``,
   which compilers emit as a single 64-bit store/load (single-copy atomic on x86-64 and
   AArch64 when aligned), so a counter is not seen torn. (``struct.pack_into("<Q")`` would
   not do: it writes byte by byte.)
2. On x86-64 (TSO) stores become visible in program order and loads are not reordered
   with loads, so a consumer that sees ``head = h`` sees every slot below ``h`` complete.
3. AArch64 may reorder both, and CPython offers no fence. So the ring does not trust
   ordering alone: every slot carries its stamp and a CRC32 of its contents, written by
   the producer, and the consumer copies a slot once and accepts the copy only when the
   stamp is the one expected and the CRC matches. A slot seen early (stale or half
   visible) fails the check and is read again on the next poll: a stale slot has an older
   stamp, and a mix of old and new bytes fails the CRC (but for a 2**-32 chance).
4. The consumer stores ``tail`` only after a branch on the checked copy, and the producer
   writes a slot only after a branch on the loaded ``tail``: stores are not speculated
   past a dependent branch on either architecture, so a slot is never overwritten while
   it is being read.

The end of a run is signalled out of band (a pipe, see :mod:`hopper_rt.mcaplog.writer`):
the kernel's locking around the pipe orders everything the producer wrote before it.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import struct
import time
import zlib
from collections.abc import Callable
from multiprocessing import shared_memory

from hopper_rt.held_signals import stop_signals_held
from hopper_rt.mcaplog.errors import LogError

MAGIC = b"HRTRING1"
HEADER_BYTES = 512
SLOT_HEADER = struct.Struct("<IHHQq")  # crc, topic id, payload length, stamp, log time ns
SLOT_HEADER_BYTES = SLOT_HEADER.size  # 24
MAX_TOPICS = 32
# Word indices (8-byte words) of the counters in the header.
W_HEAD, W_TAIL, W_DROPPED, W_DROPPED_BY = 8, 16, 24, 32
_INFO = struct.Struct("<8sII")
_CRC = struct.Struct("<I")
_STUCK_S = 0.2  # a slot below head that stays invalid this long is skipped, and counted


def slot_size_for(payload_sizes: list[int]) -> int:
    """Slot bytes for payloads up to ``max(payload_sizes)``, rounded up to 8."""
    size = SLOT_HEADER_BYTES + max(payload_sizes, default=0)
    return (size + 7) // 8 * 8


#: Ring segments are named after the process that made them, so a ring left behind by a
#: run that was killed with its writer (a group SIGKILL) can be told from a live one.
RING_PREFIX = "hopper-rt-ring-"
SHM_DIR = "/dev/shm"
_count = itertools.count()


def _new_name() -> str:
    return f"{RING_PREFIX}{os.getpid()}-{next(_count)}"


def remove_stale_rings(folder: str = SHM_DIR) -> list[str]:
    """Unlink the rings of processes that no longer exist; the names removed."""
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed  # no /dev/shm here: nothing to sweep
    for name in names:
        if not name.startswith(RING_PREFIX):
            continue
        pid_text = name[len(RING_PREFIX):].split("-", 1)[0]
        if not pid_text.isdigit() or _alive(int(pid_text)):
            continue
        with contextlib.suppress(OSError):
            os.unlink(os.path.join(folder, name))
            removed.append(name)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's
    return True


class Ring:
    """The ring buffer: :meth:`create` in the producer, :meth:`attach` in the consumer.

    Parameters
    ----------
    shm : multiprocessing.shared_memory.SharedMemory
        The segment (use :meth:`create` or :meth:`attach`).
    """

    def __init__(self, shm: shared_memory.SharedMemory):
        self.shm = shm
        self.buf = shm.buf
        magic, self.slot_size, self.n_slots = _INFO.unpack_from(self.buf, 0)
        if magic != MAGIC:
            shm.close()
            raise LogError(f"shared memory {shm.name} is not a log ring")
        self.mask = self.n_slots - 1
        self.words = self.buf[:HEADER_BYTES].cast("Q")
        self.head = self.words[W_HEAD]  # producer's own copy
        self.tail = self.words[W_TAIL]  # consumer's own copy
        self.dropped = self.words[W_DROPPED]
        self.corrupt = 0  # consumer: slots skipped after failing their check too long
        self._stuck_since: float | None = None

    @property
    def name(self) -> str:
        """The shared-memory segment's name (to attach to it)."""
        return self.shm.name

    @classmethod
    def create(cls, n_slots: int, slot_size: int) -> Ring:
        """A new, zeroed ring of ``n_slots`` (a power of two) slots of ``slot_size`` bytes.

        Every page is touched here, so the loop never takes a page fault on it later.
        """
        if n_slots < 2 or n_slots & (n_slots - 1):
            raise LogError(f"ring slots must be a power of two >= 2, not {n_slots}")
        if slot_size % 8 or slot_size < SLOT_HEADER_BYTES:
            raise LogError(f"ring slot size must be a multiple of 8 >= 24, not {slot_size}")
        size = HEADER_BYTES + n_slots * slot_size
        remove_stale_rings()
        try:
            # (The first segment starts multiprocessing's resource tracker, in this
            # process group: held, a closed terminal's SIGHUP never kills it.)
            with stop_signals_held():
                shm = shared_memory.SharedMemory(name=_new_name(), create=True, size=size)
        except OSError as err:
            raise LogError(f"cannot create a {size} byte log ring: {err}") from err
        zero = bytes(1 << 20)
        for start in range(0, size, len(zero)):
            n = min(len(zero), size - start)
            shm.buf[start:start + n] = zero[:n]
        _INFO.pack_into(shm.buf, 0, MAGIC, slot_size, n_slots)
        return cls(shm)

    @classmethod
    def attach(cls, name: str) -> Ring:
        """The ring in the shared-memory segment ``name``."""
        try:
            shm = shared_memory.SharedMemory(name=name)
        except OSError as err:
            raise LogError(f"cannot attach to the log ring {name}: {err}") from err
        return cls(shm)

    # producer ---------------------------------------------------------------------------
    def push(self, topic_id: int, log_time_ns: int, packer: struct.Struct, size: int,
             values: tuple) -> bool:
        """Write one record; False (and one more drop counted) when the ring is full.

        ``packer`` packs ``(topic_id, size, stamp, log_time_ns, *values)`` at byte 4 of a
        slot (``"<HHQq"`` + the payload format). Never blocks.
        """
        head = self.head
        words = self.words
        if head - words[W_TAIL] >= self.n_slots:
            self.count_drop(topic_id)
            return False
        buf = self.buf
        off = HEADER_BYTES + (head & self.mask) * self.slot_size
        packer.pack_into(buf, off + 4, topic_id, size, head + 1, log_time_ns, *values)
        _CRC.pack_into(buf, off, zlib.crc32(buf[off + 4:off + SLOT_HEADER_BYTES + size]))
        head += 1
        self.head = head
        words[W_HEAD] = head  # publish: after the whole slot (see the module docstring)
        return True

    def has_room(self) -> bool:
        """Whether a push now would find a free slot (the producer's view)."""
        return self.head - self.words[W_TAIL] < self.n_slots

    @property
    def consumed(self) -> int:
        """Records the consumer has taken so far, as it last published."""
        return self.words[W_TAIL]

    def count_drop(self, topic_id: int) -> None:
        """Count one dropped record of ``topic_id``."""
        words = self.words
        self.dropped += 1
        words[W_DROPPED] = self.dropped
        words[W_DROPPED_BY + topic_id] += 1

    # consumer ---------------------------------------------------------------------------
    def pending(self) -> int:
        """Records published but not consumed yet."""
        return self.words[W_HEAD] - self.tail

    def consume(self, handle: Callable[[int, int, int, bytes], None],
                max_records: int = 4096) -> int:
        """Hand up to ``max_records`` records to ``handle(topic_id, stamp, log_time_ns,
        slot)``, oldest first; ``slot`` is a private copy, the payload at byte 24.

        Returns how many were consumed. A slot below ``head`` that fails its check (see
        the module docstring) ends the batch; it is retried on the next call and skipped,
        counted in :attr:`corrupt`, only if it stays bad for 0.2 s.
        """
        words, buf, slot_size, mask = self.words, self.buf, self.slot_size, self.mask
        head = words[W_HEAD]
        tail = self.tail
        done = 0
        while tail < head and done < max_records:
            off = HEADER_BYTES + (tail & mask) * slot_size
            slot = bytes(buf[off:off + slot_size])
            crc, topic_id, size, stamp, log_time_ns = SLOT_HEADER.unpack_from(slot)
            end = SLOT_HEADER_BYTES + size
            if (stamp != tail + 1 or end > slot_size
                    or zlib.crc32(memoryview(slot)[4:end]) != crc):
                now = time.monotonic()
                if self._stuck_since is None:
                    self._stuck_since = now
                if now - self._stuck_since < _STUCK_S:
                    break
                self.corrupt += 1  # give up on this one slot
            else:
                handle(topic_id, stamp, log_time_ns, slot)
            self._stuck_since = None
            tail += 1
            done += 1
        if done:
            self.tail = tail
            words[W_TAIL] = tail
        return done

    def dropped_by_topic(self, n_topics: int) -> list[int]:
        """Drops per topic id, as the producer last published them."""
        return [self.words[W_DROPPED_BY + i] for i in range(n_topics)]

    def dropped_total(self) -> int:
        """All drops, as the producer last published them."""
        return self.words[W_DROPPED]

    # both -------------------------------------------------------------------------------
    def close(self, *, unlink: bool = False) -> None:
        """Release this side's mapping; ``unlink`` also removes the segment."""
        if self.words is not None:
            self.words.release()
            self.words = None
        self.buf = None
        self.shm.close()
        if unlink:
            with contextlib.suppress(FileNotFoundError):
                self.shm.unlink()
