#!/usr/bin/python3
"""A shipctl cluster of real processes on free loopback ports, for the `cluster` tests.

    with Cluster(Tools.from_args(args), replicas=3) as c:
        sim = c.start_sim("run")            # ship_sim through haproxy, paced
        c.wait_sim_time(sim, 200)
        c.replicas[0].kill()                # kill -9
        ...

What runs:
  - redis-server (the session store): AOF on (appendonly yes, appendfsync always), its files in
    the cluster's temporary directory, on a free port (redis has no port 0: the port is picked by
    binding). restart_redis() stops it (SIGTERM) and starts it again on the same port and
    directory, so that it reloads the AOF.
  - N ship_server replicas r1..rN: --listen, --metrics_listen on free ports, --replica_id=rK,
    --session_store=redis://127.0.0.1:PORT (unless store=False: memory only).
  - haproxy in front, with the shipped deploy/haproxy/haproxy.cfg (or $SHIPCTL_HAPROXY_CFG).
    The configuration takes its addresses from environment variables (see ENVIRONMENT below);
    its server slots r4 and r5 are declared `disabled` and filled in at run time through the
    stats socket (`set server ... addr/check-port/state`), which is how scale_out()/scale_in()
    work without a reload.

Every process is started in its own process group, with PR_SET_PDEATHSIG, and killed (SIGKILL,
the whole group) by close(): at the end of a `with`, at exit (atexit), on SIGTERM/SIGINT/SIGHUP
of this process, and by the kernel if this process dies any other way. The temporary directory
is removed unless SHIPCTL_CLUSTER_KEEP=1 (then its path is printed).

The configuration's environment (ENVIRONMENT, documented at the top of the file):
SHIPCTL_HAPROXY_BIND (HOST:PORT of the gRPC frontend), SHIPCTL_HAPROXY_STATS (path of the admin
stats socket), SHIPCTL_HAPROXY_PID (pid file), and for each slot K = 1..5: SHIPCTL_R<K>_ADDR
(HOST:PORT of its gRPC listener) and SHIPCTL_R<K>_METRICS_PORT (the port of its /metrics, where
haproxy's health check goes). The backend is `shipctl`, its servers r1..r5.

Standard library only (stale_replica.py's direct calls import the installed shipctl package
themselves).
"""
import atexit
import ctypes
import http.client
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

SKIP = 77  # CTest SKIP_RETURN_CODE of the cluster tests
BACKEND = "shipctl"  # the haproxy backend of the replicas
SLOTS = 5  # server slots r1..r5 in the haproxy configuration
SCENARIO = "sim/scenarios/paper.textproto"
REALTIME_FACTOR = 20
RTT_LIMIT_US = 1e6  # no step answered later than 1 s after it was sent

_PR_SET_PDEATHSIG = 1
_libc = ctypes.CDLL(None, use_errno=True)


def _die_with_parent():
    # Runs in the child between fork and exec: a harness killed by SIGKILL (a CTest timeout)
    # takes its processes with it.
    _libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


def log(*args):
    print("[%8.3f]" % (time.monotonic() - _T0), *args, flush=True)


_T0 = time.monotonic()


class Failure(Exception):
    """A failed expectation of a scenario."""


def check(condition, message):
    if not condition:
        raise Failure(message)


_handed_out = set()


def free_port():
    """A loopback TCP port nothing listens on now (and not handed out before by this process)."""
    for _ in range(100):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _handed_out:
            _handed_out.add(port)
            return port
    raise RuntimeError("no free port")


def wait_for(what, predicate, timeout_s, interval_s=0.02):
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise Failure("timed out after %gs waiting for %s" % (timeout_s, what))
        time.sleep(interval_s)


class Tools:
    """Paths of the binaries and of the source tree."""

    def __init__(self, ship_server, ship_sim, ship_client=None, ship_load=None, source_dir=None,
                 redis_server=None, haproxy=None):
        self.ship_server = ship_server
        self.ship_sim = ship_sim
        self.ship_client = ship_client
        self.ship_load = ship_load
        self.source_dir = source_dir or os.path.abspath(
            os.path.join(os.path.dirname(__file__), "..", ".."))
        self.redis_server = redis_server or shutil.which("redis-server") or (
            "/usr/bin/redis-server" if os.access("/usr/bin/redis-server", os.X_OK) else None)
        self.haproxy = haproxy or shutil.which("haproxy") or (
            "/usr/sbin/haproxy" if os.access("/usr/sbin/haproxy", os.X_OK) else None)

    @staticmethod
    def add_arguments(parser):
        parser.add_argument("--ship_server", required=True)
        parser.add_argument("--ship_sim", required=True)
        parser.add_argument("--ship_client")
        parser.add_argument("--ship_load")
        parser.add_argument("--source_dir")

    @classmethod
    def from_args(cls, args):
        return cls(args.ship_server, args.ship_sim, args.ship_client, args.ship_load,
                   args.source_dir)

    def missing_engines(self):
        return [name for name, path in (("redis-server", self.redis_server),
                                        ("haproxy", self.haproxy)) if not path]

    def server_has_store(self):
        """Whether this ship_server has --session_store (the shared session store)."""
        out = subprocess.run([self.ship_server, "--help"], capture_output=True, text=True).stdout
        return "--session_store" in out or "session_store" in out

    def haproxy_cfg(self):
        return os.environ.get("SHIPCTL_HAPROXY_CFG") or os.path.join(
            self.source_dir, "deploy", "haproxy", "haproxy.cfg")

    def scenario(self):
        return os.path.join(self.source_dir, SCENARIO)


class Proc:
    """One child process in its own process group, output to a log file."""

    def __init__(self, name, argv, log_path, env=None):
        self.name = name
        self.argv = argv
        self.log_path = log_path
        with open(log_path, "ab") as out:
            out.write(("--- %s: %s\n" % (time.strftime("%H:%M:%S"), " ".join(argv))).encode())
            out.flush()
            self.popen = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out,
                                          stderr=subprocess.STDOUT, start_new_session=True,
                                          preexec_fn=_die_with_parent, env=env)
        self.pid = self.popen.pid

    def alive(self):
        return self.popen.poll() is None

    def signal(self, sig):
        if self.alive():
            try:
                os.killpg(self.pid, sig)
            except ProcessLookupError:
                pass

    def wait(self, timeout_s):
        try:
            return self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise Failure("%s (pid %d) did not exit within %gs" % (self.name, self.pid, timeout_s))

    def kill(self):
        """SIGKILL to the whole group, and reap."""
        if self.popen.returncode is None:
            try:
                os.killpg(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            try:
                self.popen.wait(10)
            except subprocess.TimeoutExpired:
                pass

    def cpu_ticks(self):
        """utime + stime of the process (clock ticks), from /proc/<pid>/stat."""
        with open("/proc/%d/stat" % self.pid) as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # fields 14 and 15 of stat(5)

    def thread_states(self):
        """The state letter of each of the process's threads (stat(5) field 3), by thread id."""
        states = {}
        try:
            tids = os.listdir("/proc/%d/task" % self.pid)
        except OSError:
            raise Failure("%s (pid %d) is gone" % (self.name, self.pid))
        for tid in tids:
            try:
                with open("/proc/%d/task/%s/stat" % (self.pid, tid)) as f:
                    states[int(tid)] = f.read().rsplit(")", 1)[1].split()[0]
            except OSError:
                pass  # the thread ended meanwhile
        return states

    def stopped(self, states=None):
        """Whether every thread of the process is stopped ('T'; X, Z: exited threads)."""
        states = self.thread_states() if states is None else states
        return bool(states) and all(s in "TtXZ" for s in states.values())

    def wait_stopped(self, timeout_s=5.0):
        """After SIGSTOP: waits until every thread of the process is stopped, so that
        nothing sent to it from now on is read before SIGCONT. Raises Failure otherwise."""
        deadline = time.monotonic() + timeout_s
        while True:
            states = self.thread_states()
            if self.stopped(states):
                return
            if time.monotonic() > deadline:
                raise Failure("%s (pid %d) did not stop within %gs: thread states %s"
                              % (self.name, self.pid, timeout_s, sorted(states.items())))
            time.sleep(0.005)

    def tail(self, lines=25):
        try:
            with open(self.log_path, errors="replace") as f:
                return "".join(f.readlines()[-lines:])
        except OSError:
            return ""


def http_get(port, path="/metrics", timeout_s=2.0):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout_s)
    try:
        conn.request("GET", path)
        response = conn.getresponse()
        return response.status, response.read().decode(errors="replace")
    finally:
        conn.close()


def parse_metrics(text):
    """Prometheus text -> {'name{labels}': value}."""
    out = {}
    for line in text.splitlines():
        if not line or line.startswith("#"):
            continue
        key, _, value = line.rpartition(" ")
        try:
            out[key] = float(value)
        except ValueError:
            pass
    return out


class Redis:
    """redis-server with AOF (appendfsync always) in `directory`, on a fixed port."""

    def __init__(self, binary, directory, port, log_path):
        self.binary, self.dir, self.port, self.log_path = binary, directory, port, log_path
        self.proc = None
        os.makedirs(directory, exist_ok=True)

    def start(self):
        argv = [self.binary, "--port", str(self.port), "--bind", "127.0.0.1", "--dir", self.dir,
                "--appendonly", "yes", "--appendfsync", "always", "--save", "",
                "--protected-mode", "no", "--daemonize", "no", "--logfile", ""]
        self.proc = Proc("redis-server", argv, self.log_path)
        wait_for("redis-server on port %d" % self.port, self._ping_ok, 20)

    def _ping_ok(self):
        if not self.proc.alive():
            raise Failure("redis-server exited at start:\n" + self.proc.tail())
        try:
            return self.command("PING") == "PONG"
        except (OSError, RedisError):
            return False  # not listening yet, or still LOADING the AOF

    def stop(self, sig=signal.SIGTERM, timeout_s=20):
        self.proc.signal(sig)
        rc = self.proc.wait(timeout_s)
        return rc

    def command(self, *args, timeout_s=2.0):
        """One command over RESP; returns str, int, None or a list."""
        with socket.create_connection(("127.0.0.1", self.port), timeout=timeout_s) as s:
            payload = b"*%d\r\n" % len(args)
            for a in args:
                a = a if isinstance(a, bytes) else str(a).encode()
                payload += b"$%d\r\n%s\r\n" % (len(a), a)
            s.sendall(payload)
            reader = s.makefile("rb")
            return _read_resp(reader)


class RedisError(Exception):
    pass


def _read_resp(reader):
    line = reader.readline()
    if not line:
        raise RedisError("connection closed")
    kind, rest = line[:1], line[1:-2]
    if kind == b"+":
        return rest.decode()
    if kind == b"-":
        raise RedisError(rest.decode())
    if kind == b":":
        return int(rest)
    if kind == b"$":
        n = int(rest)
        if n < 0:
            return None
        data = reader.read(n + 2)[:-2]
        return data
    if kind == b"*":
        n = int(rest)
        return None if n < 0 else [_read_resp(reader) for _ in range(n)]
    raise RedisError("bad reply %r" % line)


def proto_varint(data, field):
    """The last value of varint field `field` in a serialised protobuf message (0 if absent)."""
    def varint(i):
        shift = value = 0
        while True:
            b = data[i]
            i += 1
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return value, i
    i, out = 0, 0
    while i < len(data):
        key, i = varint(i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = varint(i)
            if number == field:
                out = value
        elif wire == 2:
            n, i = varint(i)
            i += n
        elif wire == 1:
            i += 8
        elif wire == 5:
            i += 4
        else:
            raise ValueError("malformed message")
    return out


STORE_PREFIX = "shipctl:"  # RedisStoreOptions::key_prefix (server/service/redis_session_store.h)
SESSION_INFO_LAST_SEQ = 4  # shipctl.v1.SessionInfo.last_seq


class Replica:
    """One ship_server replica, in haproxy slot `index` (1-based) as server r<index>."""

    def __init__(self, cluster, index):
        self.cluster = cluster
        self.index = index
        self.name = "r%d" % index
        self.port = free_port()
        self.metrics_port = free_port()
        self.addr = "127.0.0.1:%d" % self.port
        self.proc = None
        self.starts = 0

    def argv(self):
        c = self.cluster
        argv = [c.tools.ship_server, "--listen=" + self.addr,
                "--metrics_listen=127.0.0.1:%d" % self.metrics_port,
                "--port_file=" + self.port_file()]
        if c.store:
            argv += ["--replica_id=" + self.name,
                     "--session_store=redis://127.0.0.1:%d" % c.redis.port]
        return argv + list(c.server_flags)

    def port_file(self):
        return os.path.join(self.cluster.dir, self.name + ".port")

    def start(self):
        if os.path.exists(self.port_file()):
            os.unlink(self.port_file())
        self.proc = Proc("ship_server " + self.name, self.argv(),
                         os.path.join(self.cluster.dir, self.name + ".log"))
        self.starts += 1

        def up():
            if not self.proc.alive():
                raise Failure("%s exited at start:\n%s" % (self.name, self.proc.tail()))
            if not os.path.exists(self.port_file()) or os.path.getsize(self.port_file()) == 0:
                return False
            try:
                return http_get(self.metrics_port)[0] == 200
            except OSError:
                return False
        wait_for(self.name + " to serve", up, 30)
        self.cluster.all_procs.append(self.proc)

    def alive(self):
        return self.proc is not None and self.proc.alive()

    def kill(self):
        """kill -9."""
        log("kill -9", self.name, "(pid %d)" % self.proc.pid)
        self.proc.signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self, timeout_s=30):
        """SIGTERM; waits for the exit, which must be 0 (drained)."""
        log("SIGTERM", self.name, "(pid %d)" % self.proc.pid)
        self.proc.signal(signal.SIGTERM)
        rc = self.proc.wait(timeout_s)
        check(rc == 0, "%s exited with %s after SIGTERM:\n%s" % (self.name, rc, self.proc.tail()))

    def metrics(self):
        status, text = http_get(self.metrics_port)
        check(status == 200, "%s /metrics answered %d" % (self.name, status))
        return parse_metrics(text)

    def metric(self, name):
        """The sum of a metric over its label sets (0 if absent)."""
        return sum(v for k, v in self.metrics().items()
                   if k == name or k.startswith(name + "{"))


class Cluster:
    def __init__(self, tools, replicas=3, store=True, server_flags=(), slots=SLOTS):
        self.tools = tools
        self.store = store
        self.server_flags = list(server_flags)
        self.slots = slots
        self.all_procs = []
        self.dir = tempfile.mkdtemp(prefix="shipctl-cluster.")
        self.redis = None
        self.haproxy = None
        self.closed = False
        self.n_initial = replicas
        self.replicas = []  # by slot: replicas[k - 1] is slot k (None: empty slot)
        self.stats_socket = os.path.join(self.dir, "haproxy.stats")
        self.haproxy_port = free_port()
        self.address = "127.0.0.1:%d" % self.haproxy_port
        atexit.register(self.close)
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, sig, _frame):
        self.close()
        sys.exit(128 + sig)

    # --- start and stop -------------------------------------------------------------------------

    def __enter__(self):
        try:
            self.start()
        except BaseException:
            self.dump_logs()
            self.close()
            raise
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            self.dump_logs()
        self.close()
        return False

    def start(self):
        log("cluster in", self.dir)
        if self.store:
            self.redis = Redis(self.tools.redis_server, os.path.join(self.dir, "redis"),
                               free_port(), os.path.join(self.dir, "redis.log"))
            self.redis.start()
            self.all_procs.append(self.redis.proc)
            log("redis-server on 127.0.0.1:%d" % self.redis.port)
        self.replicas = [Replica(self, k) for k in range(1, self.slots + 1)]
        for r in self.replicas[:self.n_initial]:
            r.start()
        log("replicas", ", ".join("%s %s (metrics %d)" % (r.name, r.addr, r.metrics_port)
                                  for r in self.replicas[:self.n_initial]),
            "store" if self.store else "memory only")
        self.start_haproxy()
        self.wait_servers_up([r.name for r in self.replicas[:self.n_initial]])
        log("haproxy on", self.address, "with", self.cfg)

    def start_haproxy(self):
        self.cfg = self.tools.haproxy_cfg()
        env = dict(os.environ)
        env["SHIPCTL_HAPROXY_BIND"] = self.address
        env["SHIPCTL_HAPROXY_STATS"] = self.stats_socket
        env["SHIPCTL_HAPROXY_PID"] = os.path.join(self.dir, "haproxy.pid")
        for r in self.replicas:
            # Every slot gets an address; those not started yet are `disabled` in the
            # configuration and get their real address at scale-out time.
            env["SHIPCTL_%s_ADDR" % r.name.upper()] = r.addr
            env["SHIPCTL_%s_METRICS_PORT" % r.name.upper()] = str(r.metrics_port)
        check_cfg = subprocess.run([self.tools.haproxy, "-c", "-q", "-f", self.cfg], env=env,
                                   capture_output=True, text=True)
        check(check_cfg.returncode == 0,
              "haproxy -c rejected %s:\n%s%s" % (self.cfg, check_cfg.stdout, check_cfg.stderr))
        self.haproxy = Proc("haproxy", [self.tools.haproxy, "-db", "-f", self.cfg],
                            os.path.join(self.dir, "haproxy.log"), env=env)
        self.all_procs.append(self.haproxy)

        def ready():
            if not self.haproxy.alive():
                raise Failure("haproxy exited at start:\n" + self.haproxy.tail())
            try:
                return "pxname" in self.admin("show stat")
            except OSError:
                return False
        wait_for("haproxy's stats socket", ready, 20)

    def close(self):
        if self.closed:
            return
        self.closed = True
        for p in reversed(self.all_procs):
            p.kill()
        if os.environ.get("SHIPCTL_CLUSTER_KEEP") == "1":
            print("cluster files kept in", self.dir, flush=True)
        else:
            shutil.rmtree(self.dir, ignore_errors=True)

    def dump_logs(self, lines=30):
        for name in sorted(os.listdir(self.dir)) if os.path.isdir(self.dir) else []:
            if name.endswith(".log"):
                path = os.path.join(self.dir, name)
                with open(path, errors="replace") as f:
                    tail = f.readlines()[-lines:]
                print("----- %s (last %d lines)" % (name, len(tail)))
                print("".join(tail), end="", flush=True)

    # --- haproxy's runtime API ------------------------------------------------------------------

    def admin(self, command, timeout_s=5.0):
        """One command on the stats socket (level admin); returns its answer."""
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(timeout_s)
            s.connect(self.stats_socket)
            s.sendall(command.encode() + b"\n")
            chunks = []
            while True:
                data = s.recv(65536)
                if not data:
                    break
                chunks.append(data)
        return b"".join(chunks).decode(errors="replace")

    def admin_ok(self, command):
        answer = self.admin(command).strip()
        # Successful set/shutdown commands answer nothing, or a note about what changed.
        bad = ("No such", "Unknown", "Require", "invalid", "Invalid", "not ", "error", "Error")
        check(not any(b in answer for b in bad), "haproxy: '%s' answered: %s" % (command, answer))
        return answer

    def server_states(self):
        """{server name: status} of the backend ('UP', 'DOWN', 'MAINT', 'no check'...)."""
        lines = self.admin("show stat").splitlines()
        header = lines[0].lstrip("# ").split(",")
        px, sv, st = header.index("pxname"), header.index("svname"), header.index("status")
        out = {}
        for line in lines[1:]:
            f = line.split(",")
            if len(f) > st and f[px] == BACKEND and f[sv] not in ("BACKEND", "FRONTEND"):
                out[f[sv]] = f[st]
        return out

    def wait_servers_up(self, names, timeout_s=20):
        wait_for("haproxy to see %s UP" % ", ".join(names),
                 lambda: all(self.server_states().get(n, "").startswith("UP") for n in names),
                 timeout_s)

    def wait_server_down(self, name, timeout_s=20):
        wait_for("haproxy to see %s down" % name,
                 lambda: not self.server_states().get(name, "").startswith("UP"), timeout_s)

    # --- scaling --------------------------------------------------------------------------------

    def scale_out(self, index):
        """Starts the replica of slot `index` and puts it into haproxy's backend (runtime API)."""
        r = self.replicas[index - 1]
        r.start()
        srv = "%s/%s" % (BACKEND, r.name)
        self.admin_ok("set server %s addr 127.0.0.1 port %d" % (srv, r.port))
        self.admin_ok("set server %s check-port %d" % (srv, r.metrics_port))
        self.admin_ok("set server %s state ready" % srv)
        self.admin_ok("enable health %s" % srv)
        self.wait_servers_up([r.name])
        log("scaled out:", r.name, "is UP in haproxy")
        return r

    def scale_in(self, index):
        """Takes slot `index` out of haproxy (maintenance), then stops its replica (SIGTERM)."""
        r = self.replicas[index - 1]
        self.admin_ok("set server %s/%s state maint" % (BACKEND, r.name))
        r.stop()
        log("scaled in:", r.name, "is in maintenance and stopped")
        return r

    def shutdown_streams(self, index):
        """Ends every stream haproxy has open on slot `index`'s server."""
        self.admin_ok("shutdown sessions server %s/r%d" % (BACKEND, index))

    # --- the replicas ---------------------------------------------------------------------------

    def running(self):
        return [r for r in self.replicas if r.alive()]

    def total(self, name):
        return {r.name: r.metric(name) for r in self.running()}

    def store_errors(self):
        """{replica: store round trips that failed} (shipctl_store_ops_total{result="error"})."""
        return {r.name: sum(v for k, v in r.metrics().items()
                            if k.startswith("shipctl_store_ops_total{") and 'result="error"' in k)
                for r in self.running()}

    def owner(self, sim=None, window_s=0.3):
        """The replica that is answering the steps now: the one whose step counter grows."""
        before = self.total("shipctl_steps_total")
        time.sleep(window_s)
        after = self.total("shipctl_steps_total")
        grown = [n for n in after if after[n] > before.get(n, 0)]
        check(len(grown) == 1, "expected one replica answering steps, got %s" % grown)
        return self.replicas[int(grown[0][1:]) - 1]

    # --- calls with ship_client ------------------------------------------------------------------

    def ship_client(self, addr, *command):
        """ship_client --server=addr COMMAND...; returns (exit status, stdout, stderr)."""
        check(self.tools.ship_client, "--ship_client is needed")
        out = subprocess.run([self.tools.ship_client, "--server=" + addr] + list(command),
                             capture_output=True, text=True)
        return out.returncode, out.stdout, out.stderr

    def create_session(self, addr):
        """CreateSession on `addr` from the paper scenario; returns the session id."""
        rc, out, err = self.ship_client(addr, "create", "--scenario=" + self.tools.scenario())
        check(rc == 0, "ship_client create on %s failed: %s" % (addr, err))
        m = re.search(r'session_id: "([^"]+)"', out)
        check(m, "no session_id in: " + out)
        return m.group(1)

    # --- the session store ----------------------------------------------------------------------

    def store_sessions(self):
        """The ids of the sessions in Redis."""
        keys = self.redis.command("KEYS", STORE_PREFIX + "s:*") or []
        return sorted(k.decode()[len(STORE_PREFIX) + 2:] for k in keys)

    def store_record(self, session_id):
        """The session's hash in Redis: {'epoch': int, 'holder': str, 'last_seq': int, ...}."""
        flat = self.redis.command("HGETALL", STORE_PREFIX + "s:" + session_id) or []
        record = {flat[i].decode(): flat[i + 1] for i in range(0, len(flat), 2)}
        check(record, "session %s is not in the store" % session_id)
        out = {"epoch": int(record["epoch"]),
               "holder": record.get("holder", b"").decode(),
               # SessionInfo in two parts, `progress` (what a step changes) merged into `info`:
               # concatenated, the later field wins, as protobuf parsing merges.
               "last_seq": proto_varint(record.get("info", b"") + record.get("progress", b""),
                                        SESSION_INFO_LAST_SEQ)}
        return out

    def restart_redis(self, sig=signal.SIGTERM):
        """Stops redis-server with `sig` (SIGTERM: a clean shutdown; SIGKILL: a crash), waits for
        the exit, and starts it again on the same port and directory: it reloads the AOF."""
        t0 = time.monotonic()
        rc = self.redis.stop(sig)
        expected = 0 if sig == signal.SIGTERM else -sig
        check(rc == expected, "redis-server exited with %s on signal %d:\n%s"
              % (rc, sig, self.redis.proc.tail()))
        self.redis.start()
        self.all_procs.append(self.redis.proc)
        log("redis-server restarted after %s on port %d (down %.3f s)"
            % (signal.Signals(sig).name, self.redis.port, time.monotonic() - t0))

    # --- ship_sim ------------------------------------------------------------------------------

    def start_sim(self, name, realtime_factor=REALTIME_FACTOR, extra=()):
        report = os.path.join(self.dir, name + ".json")
        csv = os.path.join(self.dir, name + ".csv")
        argv = [self.tools.ship_sim, "--server=" + self.address,
                "--scenario=" + self.tools.scenario(),
                "--realtime_factor=%g" % realtime_factor, "--report_json=" + report,
                "--csv=" + csv, "--quiet"] + list(extra)
        sim = Proc("ship_sim " + name, argv, os.path.join(self.dir, "sim_" + name + ".log"))
        sim.report, sim.csv = report, csv
        self.all_procs.append(sim)
        log("ship_sim", name, "started through haproxy", self.address)
        return sim

    def wait_sim_time(self, sim, t_s, timeout_s=120):
        """Waits until ship_sim's CSV reaches simulated time t_s; returns the time reached."""
        def reached():
            if not sim.alive():
                raise Failure("ship_sim ended (status %s) before t = %g s:\n%s"
                              % (sim.popen.returncode, t_s, sim.tail()))
            t = sim_time(sim.csv)
            return t if t >= t_s else None
        t = wait_for("simulated t = %g s" % t_s, reached, timeout_s, interval_s=0.01)
        return t

    def finish_sim(self, sim, timeout_s=180):
        rc = sim.wait(timeout_s)
        check(rc == 0, "ship_sim exited with %s:\n%s" % (rc, sim.tail()))
        with open(sim.report) as f:
            return json.load(f)

    def baseline(self):
        """The undisturbed report: the same scenario in process (equal to a remote run's)."""
        report = os.path.join(self.dir, "baseline.json")
        subprocess.run([self.tools.ship_sim, "--scenario=" + self.tools.scenario(),
                        "--in_process", "--report_json=" + report, "--quiet"], check=True)
        return report


def sim_time(csv):
    """Simulated time of the last complete line of a ship_sim CSV (0 if none)."""
    try:
        with open(csv, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 4096))
            tail = f.read().decode(errors="replace")
    except OSError:
        return 0.0
    t = 0.0
    for line in tail.split("\n")[:-1]:  # the last piece is incomplete (or empty)
        head = line.split(",", 1)[0]
        try:
            t = float(head)
        except ValueError:
            pass
    return t


def compare_with_baseline(tools, report_path, baseline_path):
    """The report equals the undisturbed one (scripts/compare_reports.py: 1e-9 relative, timing
    keys skipped) and no step took longer than RTT_LIMIT_US. Returns the max round trip (us)."""
    out = subprocess.run([sys.executable, os.path.join(tools.source_dir, "scripts",
                                                       "compare_reports.py"),
                          "--skip", "remote", baseline_path, report_path],
                         capture_output=True, text=True)
    print(out.stdout, end="", flush=True)
    check(out.returncode == 0, "the report differs from the undisturbed run:\n" + out.stdout
          + out.stderr)
    with open(report_path) as f:
        report = json.load(f)
    rtts = {k: v["max"] for k, v in report.items() if k.startswith("rtt_us")}
    check(rtts, "the report has no rtt_us")
    worst = max(rtts.values())
    log("round trip max: %.0f us (%s)" % (worst, "; ".join(
        "%s p50 %.0f p99 %.0f max %.0f" % (k, report[k]["p50"], report[k]["p99"], report[k]["max"])
        for k in rtts)))
    check(worst <= RTT_LIMIT_US, "a step was answered %.3f s after it was sent (limit %g s)"
          % (worst / 1e6, RTT_LIMIT_US / 1e6))
    return worst


def main(scenario, description):
    """Runs `scenario(tools, args)`; exit 0 pass, 1 fail, SKIP without redis-server/haproxy."""
    import argparse
    parser = argparse.ArgumentParser(description=description)
    Tools.add_arguments(parser)
    args = parser.parse_args()
    tools = Tools.from_args(args)
    missing = tools.missing_engines()
    if missing:
        print("SKIP: %s not installed (scripts/install-deps.sh installs them)" % " and ".join(
            missing), flush=True)
        return SKIP
    if not tools.server_has_store():
        print("FAIL: %s has no --session_store flag: the replicas cannot share sessions"
              % tools.ship_server, flush=True)
        return 1
    start = time.monotonic()
    try:
        scenario(tools, args)
    except Failure as e:
        print("FAIL: %s" % e, flush=True)
        return 1
    print("PASS in %.1f s" % (time.monotonic() - start), flush=True)
    return 0
