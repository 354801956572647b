"""Start a submission's process out of the grader's reach, and clear up after it.

As root (Gradescope, CI) the process runs as a user of its own (a fresh uid per process, no
groups), in an empty folder of its own, with limits on CPU time, memory, processes, open files
and file size, and, where the kernel allows new namespaces, without a network (an empty network
namespace) and with a mount namespace of its own: private /tmp, /var/tmp and /dev/shm, and an
empty folder mounted over the grader's folders. Without a mount namespace the grader's folders
are closed by their modes (0700, root's), which this module checks before it starts anything.
Afterwards every process of that uid is killed and every file it left in the shared temporary
folders removed. Not as root, the process runs as the grader's own user, with the limits only;
`describe()` says which of these hold, and the grader prints it.

Its files (runner.py, wire.py, the hybrid, sumtree.py, ...) reach it through the request pipe, so
nothing the grader keeps on disk is opened by it.
"""

import base64
import ctypes
import json
import os
import resource
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

UID_BASE = 200_000  # sandbox uids: UID_BASE + 64 * (pid % 4096) + a counter
CPU_SECONDS = 100  # of CPU time, for the whole process (an honest hybrid takes about 15)
MEMORY = 4 * 2**30  # bytes of address space (importing torch and numba takes about 0.8 GiB)
PROCESSES = 64  # processes and threads of the sandbox's uid
OPEN_FILES = 256
FILE_SIZE = 64 * 2**20  # bytes of any one file it writes
TMP_SIZE = "256m"  # the private /tmp's size, where there is a mount namespace
CLONE_NEWNS, CLONE_NEWNET = 0x00020000, 0x40000000
MS_NOSUID, MS_NODEV, MS_BIND, MS_REC, MS_PRIVATE = 2, 4, 4096, 16384, 1 << 18
MNT_DETACH = 2
SHARED_TMP = ("/tmp", "/var/tmp", "/dev/shm")
BOOT = (
    "import base64,json,os,struct,sys\n"
    "f=os.fdopen(int(sys.argv[1]),'rb',buffering=0)\n"
    "def take(n):\n"
    "    b=b''\n"
    "    while len(b)<n:\n"
    "        c=f.read(n-len(b))\n"
    "        if not c: sys.exit(3)\n"
    "        b+=c\n"
    "    return b\n"
    "files=json.loads(take(struct.unpack('<Q',take(8))[0]))\n"
    "for name,(data,mtime) in files.items():\n"
    "    os.makedirs(os.path.dirname(name) or '.',exist_ok=True)\n"
    "    open(name,'wb').write(base64.b64decode(data))\n"
    "    if mtime: os.utime(name,(mtime,mtime))\n"
    "sys.path.insert(0,os.getcwd())\n"
    "import runner\n"
    "runner.main(os.dup(f.fileno()),int(sys.argv[2]))\n"
)

_counter = iter(range(10**9))
_lock = threading.Lock()
_libc = ctypes.CDLL(None, use_errno=True)
_probe = {}


def is_root():
    return os.geteuid() == 0


def next_uid():
    with _lock:
        return UID_BASE + 64 * (os.getpid() % 4096) + next(_counter) % 64


def _mount(source, target, kind, flags, data):
    if _libc.mount(source, target, kind, flags, data) != 0:
        raise OSError(ctypes.get_errno(), f"mount {target}")


def namespaces():
    """{"net": bool, "mount": bool}: which namespaces a child can have here (tried once, in a
    child of its own)."""
    if "net" not in _probe:
        found = {}
        for name, flag in (("net", CLONE_NEWNET), ("mount", CLONE_NEWNS)):
            pid = os.fork()
            if pid == 0:
                ok = _libc.unshare(flag) == 0
                if ok and flag == CLONE_NEWNS:
                    try:
                        _mount(None, b"/", None, MS_REC | MS_PRIVATE, None)
                        _mount(b"tmpfs", b"/tmp", b"tmpfs", MS_NOSUID | MS_NODEV, b"size=1m")
                    except OSError:
                        ok = False
                os._exit(0 if ok else 1)
            _, status = os.waitpid(pid, 0)
            found[name] = is_root() and os.waitstatus_to_exitcode(status) == 0
        _probe.update(found)
    return dict(_probe)


def closed_to_others(path):
    """Whether a user other than its owner can reach nothing at path: some folder on the way to
    it (it included) gives others no x (or r on a file)."""
    path = Path(path).resolve()
    for folder in [path, *path.parents]:
        mode = folder.stat().st_mode
        if folder.is_dir() and not mode & 0o001 or folder == path and not mode & 0o005:
            return True
    return False


def blocking_folder(path):
    """The highest folder on the way to path that others cannot pass (no o+x), or None."""
    path = Path(path).resolve()
    for folder in reversed([path, *path.parents]):
        if folder.is_dir() and not folder.stat().st_mode & 0o001:
            return folder
    return None


def protect(folders):
    """Close the grader's folders to other users (mode 0700) where nothing else keeps them from
    the sandbox. Returns the folders whose mode was changed."""
    changed = []
    if is_root() and namespaces()["mount"]:
        return changed  # each submission process gets an empty folder mounted over them
    for folder in folders:
        folder = Path(folder)
        if is_root() and folder.exists() and not closed_to_others(folder):
            folder.chmod(0o700)
            changed.append(str(folder))
    return changed


def describe():
    """One line: what the sandbox gives a submission's process here."""
    if not is_root():
        return (
            "sandbox: not root, so submissions run as this user (they can read what it can), "
            "with limits on CPU time, memory, processes, open files and file size"
        )
    found = namespaces()
    network = "no network" if found["net"] else "the network (no network namespace here)"
    mounts = (
        "private /tmp, the grader's folders hidden"
        if found["mount"]
        else "shared /tmp cleared after it, the grader's folders closed by their modes"
    )
    return (
        f"sandbox: a user of its own, {network}, {mounts}, limits on CPU, memory, processes, files"
    )


class Jail:
    """One submission process: start(files) it, then talk to it through .requests/.replies."""

    def __init__(self, hidden=(), uid=None, scratch=None, cpu_seconds=CPU_SECONDS):
        """hidden: the grader's folders; uid: the sandbox's (a fresh one if None); scratch: a
        folder others may pass (0711) for its working folder (the system's temporary folder if
        None)."""
        self.hidden = [str(Path(h).resolve()) for h in hidden]
        self.cpu_seconds = cpu_seconds
        self.scratch = scratch
        self.root = is_root()
        self.uid = (uid or next_uid()) if self.root else os.getuid()
        self.found = namespaces() if self.root else {"net": False, "mount": False}
        self.stash = None
        self.box = None
        self.process = None

    def _limits(self):
        for limit, value in (
            (resource.RLIMIT_CPU, (self.cpu_seconds, self.cpu_seconds + 5)),
            (resource.RLIMIT_AS, (MEMORY, MEMORY)),
            (resource.RLIMIT_NOFILE, (OPEN_FILES, OPEN_FILES)),
            (resource.RLIMIT_FSIZE, (FILE_SIZE, FILE_SIZE)),
            (resource.RLIMIT_CORE, (0, 0)),
        ):
            resource.setrlimit(limit, value)
        if self.root:  # per uid: only meaningful for a uid of its own
            resource.setrlimit(resource.RLIMIT_NPROC, (PROCESSES, PROCESSES))

    def _mounts(self, pythons):
        """In the child's own mount namespace, as root: hide the grader, privatise /tmp, and
        keep the interpreter reachable if a closed folder (root's home) holds it."""
        _mount(None, b"/", None, MS_REC | MS_PRIVATE, None)
        blocked = {python: blocking_folder(python) for python in pythons}
        kept = {}
        for n, python in enumerate(p for p in pythons if blocked[p]):
            kept[python] = os.path.join(self.stash, f"python{n}")
            os.mkdir(kept[python])
            _mount(python.encode(), kept[python].encode(), None, MS_BIND | MS_REC, None)
        for folder in sorted({str(b) for b in blocked.values() if b}):
            _mount(b"tmpfs", folder.encode(), b"tmpfs", MS_NOSUID | MS_NODEV, b"mode=0755")
        for python, keep in kept.items():
            os.makedirs(python, mode=0o755, exist_ok=True)
            _mount(keep.encode(), python.encode(), None, MS_BIND | MS_REC, None)
            _libc.umount2(keep.encode(), MNT_DETACH)
        for folder in self.hidden:
            inside = any(p == folder or p.startswith(folder + os.sep) for p in pythons)
            if os.path.isdir(folder) and not inside:
                _mount(
                    b"tmpfs", folder.encode(), b"tmpfs", MS_NOSUID | MS_NODEV, b"size=1m,mode=000"
                )
        for folder in SHARED_TMP:
            if os.path.isdir(folder):
                options = f"size={TMP_SIZE},mode=1777".encode()
                _mount(b"tmpfs", folder.encode(), b"tmpfs", MS_NOSUID | MS_NODEV, options)
        os.mkdir("/tmp/box", 0o700)
        os.chown("/tmp/box", self.uid, self.uid)
        return "/tmp/box"

    def _enter(self):
        """In the child, after fork and before exec: namespaces, limits, then the uid."""
        box = self.box
        if self.found["net"]:
            _libc.unshare(CLONE_NEWNET)
        if self.found["mount"] and _libc.unshare(CLONE_NEWNS) == 0:
            box = self._mounts(self.pythons)
        os.chdir(box)
        self._limits()
        if self.root:
            os.setgroups([])
            os.setgid(self.uid)
            os.setuid(self.uid)
        os.umask(0o077)

    def start(self, files):
        """Start the process with files ({relative name: bytes or (bytes, mtime)}) in its folder."""
        self.pythons = sorted({str(Path(p).resolve()) for p in (sys.prefix, sys.base_prefix)})
        self.stash = tempfile.mkdtemp(prefix="coursework-stash-", dir=self.scratch)
        self.box = tempfile.mkdtemp(prefix="coursework-box-", dir=self.scratch)
        if self.root:
            os.chown(self.box, self.uid, self.uid)
        requests_read, requests_write = os.pipe()
        replies_read, replies_write = os.pipe()
        env = {
            "PATH": "/usr/local/bin:/usr/bin:/bin",
            "HOME": "/tmp/box" if self.found["mount"] else self.box,
        }
        env |= {"TMPDIR": env["HOME"], "LANG": "C.UTF-8", "OMP_NUM_THREADS": "1"}
        env |= {"MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
        self.process = subprocess.Popen(
            [sys.executable, "-I", "-B", "-c", BOOT, str(requests_read), str(replies_write)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            pass_fds=(requests_read, replies_write),
            env=env,
            close_fds=True,
            start_new_session=True,
            preexec_fn=self._enter,
        )
        os.close(requests_read)
        os.close(replies_write)
        self.requests = os.fdopen(requests_write, "wb")
        self.replies = os.fdopen(replies_read, "rb")
        payload = {}
        for name, data in files.items():
            data, mtime = data if isinstance(data, tuple) else (data, 0)
            payload[name] = [base64.b64encode(data).decode(), mtime]
        blob = json.dumps(payload).encode()
        self.requests.write(struct.pack("<Q", len(blob)) + blob)
        self.requests.flush()

    def stop(self):
        """Kill the process and everything its uid still runs; remove what it left behind."""
        if self.process is not None and self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.process is not None:
            self.process.wait()
        for stream in (getattr(self, "requests", None), getattr(self, "replies", None)):
            try:
                stream and stream.close()
            except OSError:
                pass
        if self.root:
            kill_uid(self.uid)
            if not self.found["mount"]:
                remove_files_of(self.uid)
        for folder in (self.box, self.stash):
            if folder:
                shutil.rmtree(folder, ignore_errors=True)

    def status(self):
        """How the process ended ('exit status N', 'signal SIGKILL'), or None while it runs."""
        code = self.process.poll() if self.process else None
        if code is None:
            return None
        if code < 0:
            return (
                f"signal {signal.Signals(-code).name}"
                if -code in signal.valid_signals()
                else f"signal {-code}"
            )
        return f"exit status {code}"


def kill_uid(uid):
    """SIGKILL every process of uid (from a child that becomes uid: kill(-1) reaches only its
    own)."""
    pid = os.fork()
    if pid == 0:
        try:
            os.setgroups([])
            os.setgid(uid)
            os.setuid(uid)
            os.kill(-1, signal.SIGKILL)
        except OSError:
            pass
        os._exit(0)
    os.waitpid(pid, 0)


def remove_files_of(uid):
    """Remove what uid left in the shared temporary folders (only it can have made them)."""
    for top in SHARED_TMP:
        entries = [os.path.join(top, n) for n in os.listdir(top)] if os.path.isdir(top) else []
        for folder in list(entries):  # folders anyone may write to hold its files too
            if (
                os.path.isdir(folder)
                and not os.path.islink(folder)
                and os.stat(folder).st_mode & 0o002
            ):
                entries += [os.path.join(folder, n) for n in os.listdir(folder)]
        for path in entries:
            try:
                if os.lstat(path).st_uid != uid:
                    continue
                if os.path.isdir(path) and not os.path.islink(path):
                    shutil.rmtree(path, ignore_errors=True)
                else:
                    os.unlink(path)
            except OSError:
                pass
