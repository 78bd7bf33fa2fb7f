# DEV SHIM - NOT COMMITTED (helper `sandbox` owns the real module)
from __future__ import annotations
import os, signal, subprocess, tempfile
from dataclasses import dataclass
SANDBOXES = ("auto", "bwrap", "process")
def available(): return ["process"]
def resolve(mode): return "process"
@dataclass(frozen=True)
class SandboxSpec:
    mode: str
    memory_mb: int
    max_procs: int = 64
    network: bool = False
class Sandboxed:
    def __init__(self, proc, mode):
        self.proc, self.mode, self.pid = proc, mode, proc.pid
    def poll(self): return self.proc.poll()
    def wait(self, timeout=None):
        try: return self.proc.wait(timeout)
        except subprocess.TimeoutExpired: return None
    def kill(self):
        try: os.killpg(self.pid, signal.SIGKILL)
        except ProcessLookupError: pass
        self.proc.wait()
    def kill_others(self):
        me = self.pid
        for d in os.listdir("/proc"):
            if d.isdigit() and int(d) != me:
                try:
                    if os.getpgid(int(d)) == me: os.kill(int(d), signal.SIGKILL)
                except (ProcessLookupError, PermissionError): pass
    def over_budget(self): return None
    def memory_bytes(self): return 0
    def peak_bytes(self): return 0
    def describe(self): return {"mode": self.mode}
def launch(argv, spec, *, env, pass_fds=(), output_path, scratch=None):
    out = open(output_path, "ab")
    p = subprocess.Popen(argv, env=env, pass_fds=pass_fds, stdout=out, stderr=out, stdin=subprocess.DEVNULL,
                         start_new_session=True)
    out.close()
    return Sandboxed(p, "process")
