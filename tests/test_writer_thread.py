"""The recorder's writer thread on its own: order, joins, parking, the depth bound, errors."""

from __future__ import annotations

import threading
import time

import pytest

from objnav_data.recording import writer_thread
from objnav_data.recording.writer_thread import WriterThread


def test_jobs_run_in_order_and_join_waits_for_the_last():
    t = WriterThread()
    done: list[int] = []
    for k in range(200):
        t.submit(lambda k=k: (time.sleep(0.002) if k == 199 else None, done.append(k)))
    t.join()  # the last job sleeps: a join that only waited for the deque to empty would miss it
    assert done == list(range(200))
    t.close()
    assert not t._thread.is_alive()


def test_a_parked_thread_wakes_for_the_next_job():
    t = WriterThread()
    t.submit(lambda: None)
    t.join()
    deadline = time.monotonic() + 5
    while not t._parked and time.monotonic() < deadline:  # idle longer than PARK_S: it waits on its event
        time.sleep(writer_thread.PARK_S / 5)
    assert t._parked
    ran = threading.Event()
    t.submit(ran.set)
    assert ran.wait(5), "a job handed to a parked writer thread never ran"
    t.join()
    t.close()


def test_at_most_depth_jobs_wait_and_the_submitter_is_held_back():
    t = WriterThread(depth=4)
    release, submitted = threading.Event(), []
    t.submit(release.wait)  # the thread is busy until released

    def submit_many() -> None:
        for k in range(10):
            t.submit(lambda: None)
            submitted.append(k)

    s = threading.Thread(target=submit_many)
    s.start()
    time.sleep(0.2)
    assert len(t._jobs) <= 5 and len(submitted) < 10  # held back, not queued without bound
    release.set()
    s.join(5)
    assert submitted == list(range(10))
    t.join()
    t.close()


def test_an_error_stops_later_jobs_and_is_raised_in_the_caller():
    t = WriterThread()
    ran: list[int] = []
    t.submit(lambda: ran.append(1))
    t.submit(lambda: (_ for _ in ()).throw(OSError(28, "No space left on device")))
    t.submit(lambda: ran.append(3))
    with pytest.raises(OSError, match="No space left"):
        t.join()
    assert ran == [1]
    with pytest.raises(OSError):
        t.submit(lambda: ran.append(4))
    t.close()
    assert ran == [1]
