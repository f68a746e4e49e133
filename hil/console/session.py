"""The console's processes: the bus agent (``hil.console.agent``: the console's node on
the bus), the controller bridge (``sma-hil controller``, reference from the bus, IDLE until armed)
and the virtual rig (``hil.runtime.rigproc.RigProcess``) unless the rig is external.
Each child dies with the console (``PR_SET_PDEATHSIG``); the UI only reads their pipes,
through reader threads that never block a child: the agent's and the controller's lines
are written non-blocking on their side, and kept here in bounded queues.

The children are started and stopped by one thread of their own, the launcher
(:meth:`ConsoleSession.launch`), alive from before the first child to after the last is waited
for: Linux sends a child its parent-death signal when the *thread* that forked it ends,
so children started from a short-lived worker thread would die with it.

``stop()`` is the one way out, whatever ended the session: the agent stops sending
references, the controller gets SIGTERM and its shutdown puts ControllerStatus IDLE and
a 0/0 HeaterCommand last on the bus (SIGKILL after ``STOP_WAIT_S``; the rig's command
timeout is then the backstop), the agent reports the last frames it saw and exits, the
rig is stopped; every child is waited for.
"""
from __future__ import annotations

import dataclasses
import json
import os
import queue
import signal
import subprocess
import sys
import threading
from collections import deque
from pathlib import Path

from drivers.errors import SmaHilError, TransportError
from drivers.transports.local_dir import pid_alive
from hil.runtime.rigproc import RigProcess
from hil.runtime.session import Session

BUS_REFERENCE = 'reference.source="bus"'
READY_WAIT_S = 60.0            # a cold numba cache on a loaded machine
STOP_WAIT_S = 5.0
RIG_DURATION_S = 1e6           # the rig child runs until stopped (or orphaned)


class Latest:
    """The newest JSON line of a child's live output, read by a thread of its own."""

    def __init__(self, stream, name: str):
        self.value = None
        threading.Thread(target=self._read, args=(stream,), name=name, daemon=True).start()

    def _read(self, stream) -> None:
        try:
            for line in stream:
                if (v := _json(line)) is not None:
                    self.value = v
        except (OSError, ValueError):        # closed under us by stop()
            pass

    def take(self):
        v, self.value = self.value, None
        return v


class Child:
    """A child speaking JSON lines on stdout; its stderr goes to a file in the run dir."""

    def __init__(self, name: str, cmd: list[str], workdir: str, stdin=False):
        self.name = name
        self.err_path = Path(workdir, f"{name}.stderr")
        with open(self.err_path, "w") as err:
            self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True,
                                         stdin=subprocess.PIPE if stdin else subprocess.DEVNULL)
        self.lines: queue.Queue = queue.Queue(maxsize=1000)
        self.latest: deque = deque(maxlen=1)
        threading.Thread(target=self._read, name=f"{name}-reader", daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            try:
                self.lines.put_nowait(line)
            except queue.Full:                   # nobody takes them: keep the newest only
                self.latest.append(line)

    def first_line(self, timeout_s: float) -> str:
        try:
            return self.lines.get(timeout=timeout_s)
        except queue.Empty:
            raise TransportError(f"the {self.name} did not start within {timeout_s:g} s"
                                 f"{self.tail()}") from None

    def take(self) -> list[str]:
        out = []
        while True:
            try:
                out.append(self.lines.get_nowait())
            except queue.Empty:
                return out + [self.latest.pop()] if self.latest else out

    def tail(self) -> str:
        try:
            lines = self.err_path.read_text().strip().splitlines()
        except OSError:
            return ""
        return f": {lines[-1]}" if lines else ""

    def exit_reason(self) -> str | None:
        rc = self.proc.poll()
        if rc is None:
            return None
        how = f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exit status {rc}"
        return f"the {self.name} ended ({how}){self.tail()}"

    def send_signal(self, sig=signal.SIGTERM) -> None:
        """``sig`` now, without waiting (``stop`` waits, and kills after ``wait_s``)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)

    def stop(self, sig=signal.SIGTERM, wait_s: float = STOP_WAIT_S) -> int:
        """``sig``, then SIGKILL after ``wait_s``; waited for.  Its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()
        finally:
            for f in (self.proc.stdin, self.proc.stdout):
                if f is not None:
                    _close(f)


class ConsoleSession:
    def __init__(self, args, cfg, bench: str):
        self.args, self.bench, self.external = args, bench, args.external_rig
        # the channel claimed, the rig process and the run directory: a session's
        self._run = Session(cfg.bus, join=self.external)
        bus_cfg, self.child_sets = self._run.bus_cfg, self._run.child_sets
        self.cfg = dataclasses.replace(cfg, bus=bus_cfg)
        self.channel = bus_cfg.channel
        sets = list(args.set or ())
        self.sets = sets if BUS_REFERENCE in sets else [*sets, BUS_REFERENCE]
        self.agent = self.controller = self.rig = self.rig_live = None
        self.workdir = None
        self.died: list[str] = []           # children that ended before stop()
        self.started = self.stopped = False
        self.unplayable = None
        self.start_error: str | None = None
        self._launcher: threading.Thread | None = None
        self._stop_asked = threading.Event()
        self._end: dict = {}

    # -- the launcher thread ------------------------------------------------------------
    def launch(self, status=lambda text: None, on_ready=lambda: None,
               on_error=lambda text: None) -> None:
        """Start everything in the launcher thread, which then waits to stop it."""
        def life():
            try:
                try:
                    self.start(status)
                except Exception as err:          # noqa: BLE001 - whatever it is, clean up
                    self.start_error = str(err) if isinstance(err, (SmaHilError, OSError)) \
                        else f"{type(err).__name__}: {err}"
                    _quietly(on_error, self.start_error)
                else:
                    _quietly(on_ready)
                self._stop_asked.wait()
            finally:
                self._end = self._stop_now()
        self._launcher = threading.Thread(target=life, name="launcher", daemon=True)
        self._launcher.start()

    # -- start ---------------------------------------------------------------------------
    def start(self, status=lambda text: None) -> None:
        """All three children at once (the rig is the slowest to start), while this process
        holds the channel: they join it, and a bench on it already is refused here, before
        any child starts.  The hold ends once the agent and the controller are up."""
        self.workdir = self._run.work()
        py, me = sys.executable, str(os.getpid())
        if self.cfg.bus.interface == "sma_local":
            self._run.open()                  # held until the agent and the controller are up
        try:
            status("starting the bus agent, the controller"
                   + ("" if self.external else " and the virtual rig") + " ...")
            self.agent = Child("bus agent", [py, "-m", "hil.console.agent", self.bench,
                                             *_sets(self.sets + self.child_sets), "--parent-pid", me],
                               self.workdir, stdin=True)
            self.controller = Child("controller", [
                py, "-m", "hil", "controller", self.bench, "--quiet", "--live",
                "--json", os.path.join(self.workdir, "controller.json"),
                "--rig-wait-s", "1e6" if self.external else "60", "--parent-pid", me,
                *_sets(self.sets + self.child_sets)], self.workdir)
            if not self.external:
                rig_sets = ["--live", *_sets(self.sets + self.child_sets)]
                self.rig = self._run.start_rig(
                    lambda work: RigProcess(self.bench, work, RIG_DURATION_S, rig_sets))
                self.rig_live = Latest(self.rig.proc.stdout, "rig-reader")
            ready = _json(self.agent.first_line(READY_WAIT_S)) or {}
            if ready.get("type") != "ready":
                raise TransportError(f"the bus agent did not start: {ready.get('text', ready)}"
                                     f"{self.agent.tail()}")
            self.unplayable = ready.get("scenario_unplayable")
            line = self.controller.first_line(READY_WAIT_S)
            if not line.startswith("READY"):
                raise TransportError(f"the controller did not start: {line.strip()}"
                                     f"{self.controller.tail()}")
        finally:
            self._run.release_bus()
        self.started = True
        status("running")

    # -- while running ------------------------------------------------------------------
    def send(self, op: str, **kw) -> bool:
        """A command for the agent; False when it is not there to take it."""
        a = self.agent
        if a is None or a.proc.poll() is not None:
            return False
        try:
            a.proc.stdin.write(json.dumps({"op": op, **kw}) + "\n")
            a.proc.stdin.flush()
        except (OSError, ValueError):
            return False
        return True

    def poll(self) -> tuple[list[dict], dict | None, dict | None]:
        """New agent messages, the controller's and the rig's newest live lines (None: no
        new one); notes children that ended."""
        msgs, live = [], None
        if not self.started:            # start() reads the ready lines itself
            return msgs, live, None
        if self.agent is not None:
            msgs = [m for m in map(_json, self.agent.take()) if m is not None]
        if self.controller is not None:
            lines = [m for m in map(_json, self.controller.take()) if m is not None]
            live = lines[-1] if lines else None
        rig = None if self.rig_live is None else self.rig_live.take()
        if not self.stopped:
            for reason in self._exit_reasons():
                if reason not in self.died:
                    self.died.append(reason)
        return msgs, live, rig

    def _exit_reasons(self):
        for c in (self.agent, self.controller):
            if c is not None and (r := c.exit_reason()) is not None:
                yield r
        if self.rig is not None and (r := self.rig.exit_reason()) is not None:
            yield r

    def stop_controller(self) -> None:
        """SIGTERM to the controller process, now (an unacknowledged emergency stop): its
        shutdown puts 0/0 last on the bus.  Not waited for here, as the UI's thread calls
        this (a wait could freeze it for STOP_WAIT_S); the session's stop waits for it and
        kills it if it has not ended, and the rig's command timeout cuts the heaters
        meanwhile."""
        if self.controller is not None:
            self.controller.send_signal(signal.SIGTERM)

    def pids(self) -> list[int]:
        cs = [self.agent, self.controller]
        return [c.proc.pid for c in cs if c is not None] + \
            ([self.rig.proc.pid] if self.rig is not None else [])

    # -- the one way out -------------------------------------------------------------------
    def stop(self, timeout_s: float = 3 * READY_WAIT_S) -> dict:
        """Heaters off last, every child stopped and waited for; what was seen at the end
        (done by the launcher thread, or here when nothing was launched)."""
        if self._launcher is None:
            return self._stop_now()
        self._stop_asked.set()
        self._launcher.join(timeout_s)
        return self._end

    def _stop_now(self) -> dict:
        if self.stopped:
            return {}
        self.poll()
        self.started, self.stopped = True, True
        out = {"controller_rc": None, "final": None}
        self.send("hold")
        try:
            if self.controller is not None:
                out["controller_rc"] = self.controller.stop()
            if self.agent is not None:
                self.send("quit")
                try:
                    self.agent.proc.wait(STOP_WAIT_S)
                except subprocess.TimeoutExpired:
                    pass
                for m in map(_json, self.agent.take()):
                    if m is not None and m.get("type") == "final":
                        out["final"] = m
                out["agent_rc"] = self.agent.stop()
        finally:
            if self.rig is not None:
                self.rig.stop()
                out["rig_rc"] = self.rig.proc.returncode
            out["controller_stats"] = _read_json(Path(self.workdir or ".", "controller.json"))
            self._run.close(read_results=False)       # the run directory removed
        out["left"] = [p for p in self.pids() if pid_alive(p)]   # zombies count
        return out


def _close(f) -> None:
    try:
        f.close()
    except OSError:                   # a reader thread still in it, a broken pipe
        pass


def _quietly(fn, *args) -> None:
    """A callback into the UI, which may be gone already (quit during the start)."""
    try:
        fn(*args)
    except Exception:                             # noqa: BLE001 - the launcher must go on
        pass


def _sets(overrides) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


def _json(line: str):
    try:
        return json.loads(line)
    except ValueError:
        return None                   # a line cut short (a dropped write): skipped


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


