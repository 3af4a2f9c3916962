"""A gmsh model for the duration of a ``with`` block, leaving gmsh as it was found.

gmsh is a process-wide singleton. The mesher and the .msh reader/writer each work in a
model of their own, remove it afterwards, and finalize gmsh only if they started it,
so that a caller who has gmsh open (a script, a GUI) keeps its state.
"""

from __future__ import annotations

import itertools
import signal
import threading
from contextlib import contextmanager

import gmsh

_counter = itertools.count()


def _restore_python_handlers() -> None:
    """Install Python's signal handlers again at the C level after gmshInitialize.

    gmshInitialize resets SIGTERM, SIGHUP, SIGSEGV and SIGFPE to their default actions
    (measured in /proc/self/status's SigCgt, gmsh 4.x) behind Python's back:
    ``signal.getsignal`` still names the handler, but a SIGTERM then ends the process
    at once (exit status 143). helixfem's command line turns SIGTERM into the
    interrupt that writes solve.json; a solve that read its .msh through gmsh lost
    that, and a killed run its session's record. Only the main thread may install
    handlers; elsewhere there are none of Python's to restore."""
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in signal.valid_signals():
        handler = signal.getsignal(sig)
        if callable(handler):
            signal.signal(sig, handler)


@contextmanager
def gmsh_model(prefix: str = "helixfem"):
    """Yield the name of a fresh, current gmsh model; quiet terminal output."""
    started = not gmsh.isInitialized()
    if started:
        # not interruptible: no SIGINT handler, so it also works outside the main thread
        gmsh.initialize(["-noenv"], readConfigFiles=False, interruptible=False)
        _restore_python_handlers()
    previous = gmsh.model.getCurrent() if not started else None
    terminal = gmsh.option.getNumber("General.Terminal")
    gmsh.option.setNumber("General.Terminal", 0)
    name = f"{prefix}-{next(_counter)}"
    gmsh.model.add(name)
    try:
        yield name
    finally:
        gmsh.model.setCurrent(name)
        gmsh.model.remove()
        gmsh.option.setNumber("General.Terminal", terminal)
        if started:
            gmsh.finalize()
        elif previous:
            try:
                gmsh.model.setCurrent(previous)
            except Exception:  # the previous model was empty/unnamed: nothing to restore
                pass
