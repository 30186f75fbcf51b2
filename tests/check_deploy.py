#!/usr/bin/python3
"""The deployment files agree with the binaries and with each other.

  check_deploy.py --source_dir DIR --ship_server BIN --ship_sim BIN --ship_health_probe BIN
                  [--haproxy /usr/sbin/haproxy] [--update_haproxy_configmap]

Reads DIR/deploy: docker-compose.yml, every k8s/*.yaml, the Dockerfiles and haproxy/haproxy.cfg.

- Every ship_server, ship_sim and ship_health_probe command line (compose commands and
  healthchecks, Kubernetes args and exec probes, Dockerfile CMD and HEALTHCHECK) passes only
  flags that the binary's --help lists; every $(VAR) of a Kubernetes command is defined.
- Ports: the ports a container publishes or declares, the probes, the Services' targetPorts, the
  health probes' --server, the session store's Redis port, and haproxy.cfg's frontend, servers
  and check ports (expanded with each deployment's environment) match the --listen and
  --metrics_listen ports of the replicas they point at; HAProxy has one server per replica.
- Redis keeps an append-only file fsynced on every write (--appendonly yes --appendfsync always).
- The HAProxy ConfigMap holds deploy/haproxy/haproxy.cfg verbatim (--update_haproxy_configmap
  rewrites it), and `haproxy -c` accepts the file with the compose, the Kubernetes and a
  loopback (tests/cluster) environment, the last without a single warning.

Prints one line per problem and exits 1 if there is any.
"""

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import tempfile

import yaml

BINARIES = ("ship_server", "ship_sim", "ship_health_probe")
HAPROXY_CFG = "deploy/haproxy/haproxy.cfg"
HAPROXY_CONFIGMAP = "deploy/k8s/haproxy-configmap.yaml"
WORKLOAD_KINDS = ("Deployment", "StatefulSet", "DaemonSet", "ReplicaSet", "Job", "Pod")


class Problems:
    def __init__(self):
        self.lines = []

    def add(self, msg):
        self.lines.append(msg)
        print(f"deploy check: FAIL: {msg}")


P = Problems()


# ---- binaries --------------------------------------------------------------------------------

def help_flags(binary):
    """The flag names a binary's --help lists ("  --name (default ...): ...")."""
    try:
        out = subprocess.run([binary, "--help"], capture_output=True, text=True, timeout=30)
    except OSError as e:
        P.add(f"cannot run {binary} --help: {e}")
        return set()
    flags = set(re.findall(r"^\s+--([A-Za-z0-9_]+)\b", out.stdout + out.stderr, re.M))
    if not flags:
        P.add(f"{binary} --help lists no flag:\n{out.stdout}{out.stderr}")
    return flags


def ship_command(argv):
    """(binary, args) of the first ship_* binary in argv (which may start with tini, sh -c ...)."""
    for i, a in enumerate(argv):
        base = os.path.basename(str(a))
        if base in BINARIES:
            return base, [str(x) for x in argv[i + 1:]]
    return None, None


def flag_values(args):
    """{name: value} of --name=value / --name value / --name (True)."""
    values = {}
    i = 0
    while i < len(args):
        a = args[i]
        if a.startswith("--"):
            name, eq, value = a[2:].partition("=")
            if eq:
                values[name] = value
            elif i + 1 < len(args) and not args[i + 1].startswith("--"):
                values[name] = args[i + 1]
                i += 1
            else:
                values[name] = True
        i += 1
    return values


def check_flags(where, binary, args, known):
    for name in flag_values(args):
        if name in known[binary] or (name.startswith("no") and name[2:] in known[binary]):
            continue
        P.add(f"{where}: {binary} has no flag --{name} (not in `{binary} --help`)")


def split_addr(addr):
    """'host:port', ':port', '[v6]:port' -> (host, port or None)."""
    addr = str(addr)
    m = re.fullmatch(r"\[([^]]*)\]:(\d+)", addr) or re.fullmatch(r"([^:]*):(\d+)", addr)
    if not m:
        return addr, None
    return m.group(1), int(m.group(2))


def listen_ports(where, values):
    """(grpc port, metrics port or None) of a ship_server command."""
    listen = values.get("listen", "127.0.0.1:50051")
    _, grpc = split_addr(listen)
    if grpc is None or grpc == 0:
        P.add(f"{where}: ship_server --listen={listen} needs a fixed port")
    metrics = None
    if values.get("metrics_listen"):
        _, metrics = split_addr(values["metrics_listen"])
        if metrics is None or metrics == 0:
            P.add(f"{where}: ship_server --metrics_listen={values['metrics_listen']} needs a fixed port")
    return grpc, metrics


def store_endpoint(where, url):
    """(host, port) of --session_store=redis://HOST:PORT[/DB]; None for unix:// or empty."""
    if not url or url.startswith("unix://"):
        return None
    m = re.fullmatch(r"redis://([^:/]+)(?::(\d+))?(?:/\d+)?", url)
    if not m:
        P.add(f"{where}: --session_store={url} is not redis://HOST:PORT[/DB] or unix:///PATH")
        return None
    return m.group(1), int(m.group(2) or 6379)


def check_redis_command(where, argv):
    """Redis's own port; AOF on with fsync always."""
    text = " ".join(str(a) for a in argv)
    if not re.search(r"--appendonly\s+yes\b", text) or not re.search(r"--appendfsync\s+always\b", text):
        P.add(f"{where}: redis-server without --appendonly yes --appendfsync always: {text}")
    m = re.search(r"--port\s+(\d+)", text)
    return int(m.group(1)) if m else 6379


# ---- haproxy.cfg -----------------------------------------------------------------------------

def expand_haproxy(text, env):
    """The lines of haproxy.cfg after .if defined()/.endif and "${VAR-default}" expansion."""
    out, stack = [], []
    for raw in text.splitlines():
        line = re.sub(r'^((?:[^"#]|"[^"]*")*)#.*$', r"\1", raw).strip()   # a comment: '#' outside quotes
        m = re.fullmatch(r"\.if\s+(!?)defined\((\w+)\)", line)
        if m:
            stack.append((m.group(2) in env) != bool(m.group(1)))
            continue
        if line == ".endif":
            stack.pop()
            continue
        if line.startswith(".") and line:
            raise ValueError(f"check_deploy.py does not understand haproxy.cfg line: {raw}")
        if not all(stack) or not line:
            continue

        def var(m):
            name, dash, default = m.group(1).partition("-")
            return env.get(name, default if dash else "")
        line = re.sub(r'"([^"]*)"', lambda q: re.sub(r"\$\{([^}]*)\}", var, q.group(1)), line)
        out.append(line.split())
    return out


def haproxy_layout(text, env):
    """{'bind': port, 'monitor': port, 'servers': [(name, host, port, check_port, disabled)]}."""
    layout = {"bind": None, "monitor": None, "servers": []}
    section = None
    for words in expand_haproxy(text, env):
        if words[0] in ("global", "defaults", "frontend", "backend", "listen", "resolvers"):
            section = (words[0], words[1] if len(words) > 1 else "")
        elif words[0] == "bind" and section == ("frontend", "shipctl"):
            layout["bind"] = split_addr(words[1])[1]
        elif words[0] == "bind" and section == ("frontend", "monitor"):
            layout["monitor"] = split_addr(words[1])[1]
        elif words[0] == "server" and section == ("backend", "shipctl"):
            host, port = split_addr(words[2])
            check = int(words[words.index("port") + 1]) if "port" in words else port
            layout["servers"].append((words[1], host, port, check, "disabled" in words))
    return layout


def haproxy_check(haproxy, cfg_text, env, where, zero_warnings=False):
    if not haproxy:
        return
    with tempfile.TemporaryDirectory() as tmp:
        cfg = os.path.join(tmp, "haproxy.cfg")
        with open(cfg, "w") as f:
            f.write(cfg_text)
        run_env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin")}
        run_env.update(env)
        # Where the socket would be in the container does not exist here.
        run_env["SHIPCTL_HAPROXY_STATS"] = os.path.join(tmp, "admin.sock")
        cmd = [haproxy, "-c", "-f", cfg] + (["-dW"] if zero_warnings else [])
        r = subprocess.run(cmd, capture_output=True, text=True, env=run_env, timeout=60)
        if r.returncode != 0:
            P.add(f"{where}: `haproxy -c{' -dW' if zero_warnings else ''}` fails:\n{r.stdout}{r.stderr}")


# ---- docker compose --------------------------------------------------------------------------

def compose_argv(value):
    if value is None:
        return []
    if isinstance(value, str):
        return shlex.split(value)
    return [str(v) for v in value]


def compose_env(service):
    env = service.get("environment") or {}
    if isinstance(env, list):
        env = dict(e.split("=", 1) if "=" in e else (e, "") for e in env)
    return {k: "" if v is None else str(v) for k, v in env.items()}


def compose_container_port(entry):
    if isinstance(entry, dict):
        return int(entry["target"])
    return int(str(entry).split("/")[0].split(":")[-1])


def check_compose(src, known, haproxy, cfg_text):
    path = os.path.join(src, "deploy/docker-compose.yml")
    with open(path) as f:
        doc = yaml.safe_load(f)
    services = doc.get("services") or {}
    commands = []   # (where, service, binary, values)
    for name, svc in services.items():
        argv = compose_argv(svc.get("entrypoint")) + compose_argv(svc.get("command"))
        test = compose_argv((svc.get("healthcheck") or {}).get("test"))
        if test[:1] == ["CMD-SHELL"]:
            test = shlex.split(" ".join(test[1:]))
        for what, line in (("command", argv), ("healthcheck", test)):
            binary, args = ship_command(line)
            if binary:
                where = f"docker-compose.yml: {name} {what}"
                check_flags(where, binary, args, known)
                commands.append((where, name, binary, flag_values(args)))

    servers = {}   # service -> (grpc, metrics)
    for where, name, binary, values in commands:
        if binary == "ship_server" and where.endswith("command"):
            servers[name] = listen_ports(where, values)
    haproxy_services = [n for n, s in services.items()
                        if any("haproxy.cfg" in str(v) for v in s.get("volumes") or [])]
    if len(haproxy_services) != 1:
        P.add(f"docker-compose.yml: expected one service mounting haproxy.cfg, found {haproxy_services}")
    layout = None
    if haproxy_services:
        hname = haproxy_services[0]
        hsvc = services[hname]
        for v in hsvc.get("volumes") or []:
            if "haproxy.cfg" in str(v):
                mounted = os.path.normpath(os.path.join(src, "deploy", str(v).split(":")[0]))
                if mounted != os.path.normpath(os.path.join(src, HAPROXY_CFG)):
                    P.add(f"docker-compose.yml: {hname} mounts {v}, not {HAPROXY_CFG}")
        env = compose_env(hsvc)
        layout = haproxy_layout(cfg_text, env)
        for entry in hsvc.get("ports") or []:
            if compose_container_port(entry) not in (layout["bind"], layout["monitor"]):
                P.add(f"docker-compose.yml: {hname} publishes {entry}: haproxy.cfg binds "
                      f"{layout['bind']} and {layout['monitor']}")
        ring = set()
        for sname, host, port, check, disabled in layout["servers"]:
            if host not in servers:
                if not disabled:   # a disabled server is a spare slot for scaling out
                    P.add(f"docker-compose.yml: haproxy server {sname} -> {host}:{port}: no ship_server service {host}")
                continue
            if host in ring:
                P.add(f"docker-compose.yml: haproxy server {sname} -> {host}: {host} is in two server lines")
            if not disabled:
                ring.add(host)
            grpc, metrics = servers[host]
            if port != grpc:
                P.add(f"docker-compose.yml: haproxy server {sname} -> {host}:{port}, but {host} --listen port is {grpc}")
            if check != metrics:
                P.add(f"docker-compose.yml: haproxy server {sname} checks port {check}, but {host} --metrics_listen port is {metrics}")
        for host in sorted(set(servers) - ring):
            P.add(f"docker-compose.yml: ship_server service {host} is in no haproxy server line")
        haproxy_check(haproxy, cfg_text, env, "docker-compose.yml haproxy environment")

    for where, name, binary, values in commands:
        svc = services[name]
        if binary == "ship_server" and name in servers:
            grpc, metrics = servers[name]
            for entry in svc.get("ports") or []:
                if compose_container_port(entry) not in (grpc, metrics):
                    P.add(f"{where}: publishes {entry}, but --listen/--metrics_listen ports are {grpc}/{metrics}")
            store = store_endpoint(where, values.get("session_store"))
            if store:
                host, port = store
                rsvc = services.get(host)
                if rsvc is None:
                    P.add(f"{where}: --session_store host {host} is no compose service")
                else:
                    rport = check_redis_command(f"docker-compose.yml: {host}",
                                                compose_argv(rsvc.get("command")))
                    if rport != port:
                        P.add(f"{where}: --session_store port {port}, but {host} listens on {rport}")
        if binary in ("ship_sim", "ship_health_probe") and "server" in values:
            host, port = split_addr(values["server"])
            if host in ("127.0.0.1", "localhost", "[::1]"):
                if name in servers and port != servers[name][0]:
                    P.add(f"{where}: --server={values['server']}, but {name} --listen port is {servers[name][0]}")
            elif host in servers:
                if port != servers[host][0]:
                    P.add(f"{where}: --server={values['server']}, but {host} --listen port is {servers[host][0]}")
            elif layout and host in haproxy_services:
                if port != layout["bind"]:
                    P.add(f"{where}: --server={values['server']}, but haproxy.cfg binds {layout['bind']}")
            else:
                P.add(f"{where}: --server host {host} is no compose service")
    return len(commands)


# ---- Kubernetes ------------------------------------------------------------------------------

def pod_spec(doc):
    kind = doc.get("kind")
    if kind == "Pod":
        return doc.get("spec") or {}
    if kind == "Job":
        return doc["spec"]["template"]["spec"]
    return doc["spec"]["template"]["spec"]


def pod_labels(doc):
    if doc.get("kind") == "Pod":
        return doc["metadata"].get("labels") or {}
    return doc["spec"]["template"]["metadata"].get("labels") or {}


def container_env(container, configmaps, namespace, pod_name):
    """The container's environment as Kubernetes builds it ($(VAR) in values expanded)."""
    env = {}
    for ref in container.get("envFrom") or []:
        cm = (ref.get("configMapRef") or {}).get("name")
        if cm is not None:
            env.update({k: str(v) for k, v in (configmaps.get(cm) or {}).items()})
    for e in container.get("env") or []:
        if "value" in e:
            env[e["name"]] = expand_k8s(str(e["value"]), env)
        else:
            field = ((e.get("valueFrom") or {}).get("fieldRef") or {}).get("fieldPath")
            env[e["name"]] = {"metadata.namespace": namespace,
                              "metadata.name": pod_name}.get(field, f"<{field}>")
    return env


def expand_k8s(value, env, where=None):
    def var(m):
        if m.group(1) in env:
            return env[m.group(1)]
        if where:
            P.add(f"{where}: $({m.group(1)}) is defined neither in env nor in envFrom")
        return m.group(0)
    return re.sub(r"\$\(([A-Za-z_][A-Za-z0-9_]*)\)", var, value)


def resolve_port(port, containers):
    """A probe's or targetPort's port (number or name) -> the container port number, or None."""
    for c in containers:
        for p in c.get("ports") or []:
            if port == p.get("name") or port == p.get("containerPort"):
                return p["containerPort"]
    return None


def probes(container):
    for kind in ("startupProbe", "readinessProbe", "livenessProbe"):
        if container.get(kind):
            yield kind, container[kind]


def check_k8s(src, known, haproxy, cfg_text):
    k8s_dir = os.path.join(src, "deploy/k8s")
    docs = []
    for fname in sorted(os.listdir(k8s_dir)):
        if fname.endswith((".yaml", ".yml")):
            with open(os.path.join(k8s_dir, fname)) as f:
                docs += [(fname, d) for d in yaml.safe_load_all(f) if d]
    configmaps = {d["metadata"]["name"]: d.get("data") or {} for _, d in docs if d.get("kind") == "ConfigMap"}
    workloads = [(f, d) for f, d in docs if d.get("kind") in WORKLOAD_KINDS]
    services = {d["metadata"]["name"]: (f, d) for f, d in docs if d.get("kind") == "Service"}
    namespace = "default"
    n_commands = 0
    info = {}   # workload name -> dict(servers=[(container, grpc, metrics)], ...)

    for fname, w in workloads:
        wname = w["metadata"]["name"]
        spec = pod_spec(w)
        containers = (spec.get("initContainers") or []) + spec.get("containers", [])
        winfo = info.setdefault(wname, {"doc": w, "file": fname, "ship_server": None,
                                        "redis_port": None, "containers": containers})
        for c in containers:
            env = container_env(c, configmaps, namespace, f"{wname}-0")
            base = f"{fname}: {w['kind']} {wname} container {c['name']}"
            lines = [("args", [str(a) for a in (c.get("command") or []) + (c.get("args") or [])])]
            for kind, probe in probes(c):
                if "exec" in probe:
                    lines.append((kind, [str(a) for a in probe["exec"]["command"]]))
            for what, argv in lines:
                argv = [expand_k8s(a, env, f"{base} {what}") for a in argv]
                binary, args = ship_command(argv)
                if binary:
                    n_commands += 1
                    check_flags(f"{base} {what}", binary, args, known)
                    values = flag_values(args)
                    if binary == "ship_server" and what == "args":
                        grpc, metrics = listen_ports(base, values)
                        winfo["ship_server"] = (grpc, metrics, values)
                        declared = {p.get("containerPort") for p in c.get("ports") or []}
                        for port, flag in ((grpc, "--listen"), (metrics, "--metrics_listen")):
                            if port is not None and port not in declared:
                                P.add(f"{base}: {flag} port {port} is no containerPort ({sorted(declared)})")
                        for kind, probe in probes(c):
                            if "grpc" in probe and probe["grpc"].get("port") != grpc:
                                P.add(f"{base}: {kind} grpc port {probe['grpc'].get('port')}, but --listen port is {grpc}")
                    if binary == "ship_health_probe" and "server" in values:
                        port = split_addr(values["server"])[1]
                        if winfo["ship_server"] and port != winfo["ship_server"][0]:
                            P.add(f"{base} {what}: --server={values['server']}, but --listen port is {winfo['ship_server'][0]}")
                if argv and os.path.basename(argv[0]) == "redis-server" and what == "args":
                    winfo["redis_port"] = check_redis_command(base, argv)
                    if winfo["redis_port"] not in {p.get("containerPort") for p in c.get("ports") or []}:
                        P.add(f"{base}: redis --port {winfo['redis_port']} is no containerPort")
            for kind, probe in probes(c):
                for key in ("httpGet", "tcpSocket", "grpc"):
                    if key in probe and resolve_port(probe[key].get("port"), [c]) is None:
                        P.add(f"{base}: {kind} port {probe[key].get('port')} is no containerPort")
            winfo.setdefault("env", {})[c["name"]] = env

    # Services select pods, and their targetPorts exist there.
    for sname, (fname, s) in services.items():
        selector = s["spec"].get("selector") or {}
        matched = [i for i in info.values()
                   if selector and all(pod_labels(i["doc"]).get(k) == v for k, v in selector.items())]
        if not matched:
            P.add(f"{fname}: Service {sname} selects no workload ({selector})")
        for p in s["spec"].get("ports") or []:
            target = p.get("targetPort", p.get("port"))
            for i in matched:
                if resolve_port(target, i["containers"]) is None:
                    P.add(f"{fname}: Service {sname} port {p.get('name')} targetPort {target} "
                          f"is no container port of {i['doc']['metadata']['name']}")

    def service_workloads(sname):
        if sname not in services:
            return []
        selector = services[sname][1]["spec"].get("selector") or {}
        return [i for i in info.values()
                if selector and all(pod_labels(i["doc"]).get(k) == v for k, v in selector.items())]

    # The session store points at a Redis Service whose pods listen there.
    for wname, i in info.items():
        if not i["ship_server"]:
            continue
        where = f"{i['file']}: {wname}"
        store = store_endpoint(where, i["ship_server"][2].get("session_store"))
        if not store:
            continue
        host, port = store
        sname = host.split(".")[0]
        if sname not in services:
            P.add(f"{where}: --session_store host {host} is no Service")
            continue
        sport = [p for p in services[sname][1]["spec"]["ports"] if p["port"] == port]
        if not sport:
            P.add(f"{where}: --session_store port {port} is no port of Service {sname}")
            continue
        for r in service_workloads(sname):
            target = resolve_port(sport[0].get("targetPort", port), r["containers"])
            if r["redis_port"] is None:
                P.add(f"{where}: Service {sname} selects {r['doc']['metadata']['name']}, which runs no redis-server")
            elif target != r["redis_port"]:
                P.add(f"{where}: Service {sname} port {port} reaches {target}, but redis listens on {r['redis_port']}")

    # HAProxy: its ConfigMap is haproxy.cfg, its servers are the replicas, one line each.
    haproxies = []
    for wname, i in info.items():
        spec = pod_spec(i["doc"])
        for v in spec.get("volumes") or []:
            cm = (v.get("configMap") or {}).get("name")
            if cm and "haproxy.cfg" in (configmaps.get(cm) or {}):
                haproxies.append((wname, i, cm))
    if len(haproxies) != 1:
        P.add(f"deploy/k8s: expected one workload mounting a ConfigMap with haproxy.cfg, found {[h[0] for h in haproxies]}")
    for wname, i, cm in haproxies:
        if configmaps[cm]["haproxy.cfg"] != cfg_text:
            P.add(f"deploy/k8s: ConfigMap {cm}'s haproxy.cfg differs from {HAPROXY_CFG}: "
                  f"run /usr/bin/python3 tests/check_deploy.py --source_dir . --update_haproxy_configmap")
        where = f"{i['file']}: {wname}"
        c = i["containers"][0]
        env = i["env"][c["name"]]
        layout = haproxy_layout(cfg_text, env)
        for port, what in ((layout["bind"], "frontend"), (layout["monitor"], "monitor")):
            if resolve_port(port, [c]) is None:
                P.add(f"{where}: haproxy.cfg {what} port {port} is no containerPort")
        replicas = {}   # (statefulset, ordinal) -> server name
        enabled = set()
        for sname, host, port, check, disabled in layout["servers"]:
            labels = host.split(".")
            m = re.fullmatch(r"(.+)-(\d+)", labels[0])
            sts = [x for x in info.values() if m and x["doc"]["kind"] == "StatefulSet"
                   and x["doc"]["metadata"]["name"] == m.group(1)
                   and len(labels) > 1 and x["doc"]["spec"].get("serviceName") == labels[1]]
            if not sts or not sts[0]["ship_server"]:
                P.add(f"{where}: haproxy server {sname} -> {host}: not a pod of a ship_server StatefulSet "
                      f"(<name>-<ordinal>.<serviceName>.<namespace>.svc...); HAProxy's hash ring needs one "
                      f"stable name per replica")
                continue
            s = sts[0]
            ordinal = int(m.group(2))
            grpc, metrics, _ = s["ship_server"]
            if ordinal >= s["doc"]["spec"].get("replicas", 1) and not disabled:
                P.add(f"{where}: haproxy server {sname} -> {host}: {s['doc']['metadata']['name']} has "
                      f"{s['doc']['spec'].get('replicas', 1)} replicas")
            if (m.group(1), ordinal) in replicas:
                P.add(f"{where}: haproxy servers {replicas[(m.group(1), ordinal)]} and {sname} both -> {host}")
            replicas[(m.group(1), ordinal)] = sname
            if not disabled:
                enabled.add((m.group(1), ordinal))
            elif ordinal < s["doc"]["spec"].get("replicas", 1):
                P.add(f"{where}: haproxy server {sname} -> {host} is disabled, but "
                      f"{s['doc']['metadata']['name']} runs that pod")
            if labels[2:3] != [namespace] and labels[2:3] != ["<metadata.namespace>"]:
                P.add(f"{where}: haproxy server {sname} -> {host}: namespace label is not $(POD_NAMESPACE)")
            if port != grpc:
                P.add(f"{where}: haproxy server {sname} -> {host}:{port}, but --listen port is {grpc}")
            if check != metrics:
                P.add(f"{where}: haproxy server {sname} checks port {check}, but --metrics_listen port is {metrics}")
        for x in info.values():
            if x["doc"]["kind"] == "StatefulSet" and x["ship_server"]:
                name = x["doc"]["metadata"]["name"]
                for n in range(x["doc"]["spec"].get("replicas", 1)):
                    if (name, n) not in enabled:
                        P.add(f"{where}: pod {name}-{n} is in no enabled haproxy server line "
                              f"(SHIPCTL_R{n + 1}_ADDR; r4 and r5 are disabled spare slots)")
        haproxy_check(haproxy, cfg_text, env, f"{where} environment")
    for x in info.values():
        if x["doc"]["kind"] != "StatefulSet" and x["ship_server"] and \
                x["doc"]["spec"].get("replicas", 1) > 1:
            P.add(f"{x['file']}: {x['doc']['kind']} {x['doc']['metadata']['name']} runs several "
                  f"ship_server replicas without stable names for HAProxy's servers")
    return n_commands


# ---- Dockerfiles -----------------------------------------------------------------------------

def check_dockerfiles(src, known):
    n = 0
    for root, _, files in os.walk(os.path.join(src, "deploy")):
        for fname in sorted(files):
            if fname != "Dockerfile" and not fname.endswith(".Dockerfile"):
                continue
            path = os.path.join(root, fname)
            with open(path) as f:
                text = re.sub(r"\\\n", " ", f.read())
            rel = os.path.relpath(path, src)
            for m in re.finditer(r"^(CMD|HEALTHCHECK\b.*?\bCMD|ENTRYPOINT)\s+(\[.*\])\s*$", text, re.M):
                try:
                    argv = json.loads(m.group(2))
                except json.JSONDecodeError:
                    P.add(f"{rel}: not a JSON array: {m.group(2)}")
                    continue
                binary, args = ship_command(argv)
                if binary:
                    n += 1
                    check_flags(f"{rel}: {m.group(1).split()[0]}", binary, args, known)
                if argv and os.path.basename(argv[0]) == "redis-server":
                    check_redis_command(rel, argv)
    return n


# ---- main ------------------------------------------------------------------------------------

def configmap_text(cfg_text):
    body = "".join(f"    {line}\n" if line else "\n" for line in cfg_text.splitlines())
    return ("# Generated from deploy/haproxy/haproxy.cfg by tests/check_deploy.py "
            "--update_haproxy_configmap;\n"
            "# edit that file, not this one (the check fails when the two differ).\n"
            "apiVersion: v1\nkind: ConfigMap\nmetadata:\n  name: shipctl-haproxy\n  labels:\n"
            "    app.kubernetes.io/name: shipctl\n    app.kubernetes.io/component: haproxy\n"
            "data:\n  haproxy.cfg: |\n" + body)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--source_dir", required=True)
    for b in BINARIES:
        ap.add_argument(f"--{b}", help=f"the {b} binary (required unless only updating the ConfigMap)")
    ap.add_argument("--haproxy", default="/usr/sbin/haproxy",
                    help="haproxy binary for `haproxy -c`; skipped (with a note) when absent")
    ap.add_argument("--update_haproxy_configmap", action="store_true",
                    help=f"rewrite {HAPROXY_CONFIGMAP} from {HAPROXY_CFG} first")
    a = ap.parse_args()
    src = a.source_dir
    with open(os.path.join(src, HAPROXY_CFG)) as f:
        cfg_text = f.read()
    if a.update_haproxy_configmap:
        with open(os.path.join(src, HAPROXY_CONFIGMAP), "w") as f:
            f.write(configmap_text(cfg_text))
        print(f"deploy check: wrote {HAPROXY_CONFIGMAP}")
        if not any(getattr(a, b) for b in BINARIES):
            return 0
    missing = [b for b in BINARIES if not getattr(a, b)]
    if missing:
        ap.error("missing " + ", ".join(f"--{b}" for b in missing))
    haproxy = a.haproxy if os.access(a.haproxy, os.X_OK) else None
    if not haproxy:
        print(f"deploy check: note: {a.haproxy} not found, `haproxy -c` skipped")
    known = {b: help_flags(getattr(a, b)) for b in BINARIES}

    n = check_compose(src, known, haproxy, cfg_text)
    n += check_k8s(src, known, haproxy, cfg_text)
    n += check_dockerfiles(src, known)
    # The cluster tests' layout: three replicas on loopback ports, no name to resolve.
    loopback = {"SHIPCTL_HAPROXY_BIND": "127.0.0.1:50050", "SHIPCTL_HAPROXY_PID": "/dev/null"}
    for r in range(1, 6):
        loopback[f"SHIPCTL_R{r}_ADDR"] = f"127.0.0.1:{50050 + r}"
        loopback[f"SHIPCTL_R{r}_METRICS_PORT"] = str(9463 + r)
    haproxy_check(haproxy, cfg_text, loopback, f"{HAPROXY_CFG} with loopback replicas", zero_warnings=True)
    if n < 5:
        P.add(f"only {n} ship_* command lines found in deploy/: the parser is broken")
    if P.lines:
        print(f"deploy check: {len(P.lines)} problem(s) in {n} command lines")
        return 1
    print(f"deploy check: OK: {n} command lines, every flag known, ports consistent"
          + (", haproxy -c passes" if haproxy else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
