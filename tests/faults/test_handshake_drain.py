"""Issue 27, row 7 (the cold first run's 5 foreign messages and 1 late command), ROS-free.

A controller busy at the start (a first run compiles its kernels, then collects) leaves the plant's sample 0
and its handshake repeats queued; the wait set drains them topic by topic (all p1, then all p2, ...). The
repeats' values were counted foreign (a second value for one channel and stamp) and the partial repeat was
answered later as an incomplete sample 0: a late command at the plant."""

from __future__ import annotations

from absorber_ros.assembly import SampleAssembler

TAG = "cafe0001-1-1"


def test_handshake_repeats_drained_together_are_neither_foreign_nor_answered_twice():
    answered: list[tuple[int, list[float]]] = []
    asm = SampleAssembler(lambda ns, v: answered.append((ns, v)))
    for i in range(6):  # two copies of sample 0 per channel, channel by channel
        asm.add(0, i, 1.0 + i, TAG, 10)
        asm.add(0, i, 1.0 + i, TAG, 11)
    assert [ns for ns, _ in answered] == [0] and asm.n.foreign == 0
    for i in range(6):  # the plant heard the answer: sample 1
        asm.add(100_000, i, 2.0, TAG, 20)
    assert [ns for ns, _ in answered] == [0, 100_000], answered  # no incomplete sample 0 answered again
    assert asm.n.foreign == 0 and asm.n.incomplete == 0


def test_a_complete_repeat_of_sample_0_is_answered_again():
    """The handshake itself still works: the answer was lost, the plant repeats sample 0, it is answered."""
    answered: list[int] = []
    asm = SampleAssembler(lambda ns, v: answered.append(ns))
    for _ in range(2):
        for i in range(6):
            asm.add(0, i, 1.0, TAG, 10)
    assert answered == [0, 0] and asm.n.foreign == 0


def test_a_second_value_mid_run_is_still_foreign():
    asm = SampleAssembler(lambda ns, v: None)
    for i in range(6):
        asm.add(0, i, 1.0, TAG, 10)
    asm.add(100_000, 0, 1.0, TAG, 20)
    asm.add(100_000, 0, 1.5, TAG, 21)
    assert asm.n.foreign == 1
