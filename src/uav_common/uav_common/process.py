"""Child-process hygiene shared by the launcher, the trainer and the bench scripts (no rclpy)."""
import signal


def die_with_parent(sig=signal.SIGTERM):
    """Ask Linux to send ``sig`` to this process when its parent dies (no-op elsewhere).

    For ``subprocess.Popen(preexec_fn=...)``: a node whose parent is SIGKILLed would otherwise
    live on as an orphan (and publish into the next run's graph); with this it gets SIGTERM and
    shuts down cleanly (nodes finalize, e.g. the recorder's bag).
    """
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, int(sig), 0, 0, 0)
    except (OSError, AttributeError):
        pass
