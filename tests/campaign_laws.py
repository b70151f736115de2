"""A user force law for the campaign tests' error rows (loaded through `disturbance.custom`)."""


def fails_above_4_mps(t: float, u: float, v: float) -> float:
    """Zero, but raises once the object moves faster than 4 m/s (a law with a limited domain)."""
    if v > 4.0:
        raise ValueError(f"force law defined for v <= 4 m/s, got v = {v:.3f} m/s")
    return 0.0


def kills_the_process_above_4_mps(t: float, u: float, v: float) -> float:
    """Zero, but ends the whole worker process once v > 4 m/s (a crashing extension module)."""
    if v > 4.0:
        import os

        os._exit(3)
    return 0.0


def stops_the_process_above_4_mps(t: float, u: float, v: float) -> float:
    """Zero, but stops the whole worker process (SIGSTOP: every thread, as a debugger or a frozen machine would)
    once v > 4 m/s."""
    if v > 4.0:
        import os
        import signal

        os.kill(os.getpid(), signal.SIGSTOP)
    return 0.0


def holds_the_interpreter_above_4_mps(t: float, u: float, v: float) -> float:
    """Zero, but once v > 4 m/s calls C that never returns holding the interpreter (a stuck extension module)."""
    if v > 4.0:
        import ctypes

        ctypes.PyDLL(None).sleep(100000)
    return 0.0


def sleeps_in_c_above_4_mps(t: float, u: float, v: float) -> float:
    """Zero, but once v > 4 m/s calls C that does not return for a long time, the interpreter released (as
    compiled code does): a timeout's exception waits for its return."""
    if v > 4.0:
        import ctypes

        ctypes.CDLL(None).sleep(100000)
    return 0.0


def _first_time() -> bool:
    """Whether this is the first call of any process of the machine: creates the file named by
    ``ABSORBER_TEST_ONCE`` (holding this process's id) if it does not exist yet."""
    import os

    try:
        fd = os.open(os.environ["ABSORBER_TEST_ONCE"], os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return False
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    return True


def kills_the_process_once_above_4_mps(t: float, u: float, v: float) -> float:
    """Zero, but the first time any process of the machine gets v > 4 m/s it ends (as a worker the out-of-memory
    killer picks, or one a user kills, does): the file named by ``ABSORBER_TEST_ONCE`` marks that it happened."""
    if v > 4.0 and _first_time():
        import os

        os._exit(9)
    return 0.0


def fails_above_4_mps_until_marked(t: float, u: float, v: float) -> float:
    """Zero, but raises once v > 4 m/s while the file named by ``ABSORBER_TEST_ONCE`` does not exist (a cause
    that goes away: a full disk, a licence server, a loaded machine's timeout)."""
    if v > 4.0:
        import os

        if not os.path.exists(os.environ["ABSORBER_TEST_ONCE"]):
            raise RuntimeError("the resource this law needs is not there yet")
    return 0.0


def stops_the_process_once_above_4_mps(t: float, u: float, v: float) -> float:
    """Zero, but the first time any process of the machine gets v > 4 m/s it stops (SIGSTOP: a frozen machine);
    the file named by ``ABSORBER_TEST_ONCE`` marks that it happened."""
    if v > 4.0 and _first_time():
        import os
        import signal

        os.kill(os.getpid(), signal.SIGSTOP)
    return 0.0
