#!/usr/bin/python3
"""The deployment files agree with the binaries and with each other.

  check_deploy.py --source_dir DIR --ship_server BIN --ship_sim BIN --ship_health_probe BIN
                  [--haproxy /usr/sbin/haproxy] [--kubectl kubectl] [--update_haproxy_configmap]

Reads DIR/deploy: docker-compose.yml, the kustomize tree k8s/base + k8s/overlays/*, the
Dockerfiles and haproxy/haproxy.cfg.

- Every ship_server, ship_sim and ship_health_probe command line (compose commands and
  healthchecks, Kubernetes args and exec probes, Dockerfile CMD and HEALTHCHECK) passes only
  flags that the binary's --help lists; every $(VAR) of a Kubernetes command is defined.
- Ports: the ports a container publishes or declares, the probes, the Services' targetPorts, the
  health probes' --server, the session store's Redis port, and haproxy.cfg's frontend, servers
  and check ports (expanded with each deployment's environment) match the --listen and
  --metrics_listen ports of the replicas they point at; HAProxy has one server per replica.
- Redis keeps an append-only file fsynced on every write (--appendonly yes --appendfsync always).
- Kustomize: every resource a kustomization.yaml lists exists (and every manifest in base is
  listed); each overlay's patches and replicas name resources of what it builds on. Each overlay
  is rendered (by this script; when `kubectl` is installed its `kubectl kustomize` must render
  the same objects) and checked like base, plus: ship_server's liveness and readiness probes ask
  distinct grpc.health.v1 services (ShipServer::kLivenessService and ""), the grace period
  outlasts preStop + --drain_deadline_s and so does the liveness probe's failure budget; every
  image is pinned (a tag, not latest; the shipctl images at the project version); containers
  run as non-root with a read-only root and no capabilities; no prometheus.io annotations
  (overlays/monitoring has ServiceMonitors, whose ports must exist); NetworkPolicy ports exist;
  in prod every Deployment/StatefulSet has a PodDisruptionBudget and every container requests
  and limits cpu and memory.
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
import shutil
import subprocess
import sys
import tempfile

import yaml

BINARIES = ("ship_server", "ship_sim", "ship_health_probe")
HAPROXY_CFG = "deploy/haproxy/haproxy.cfg"
HAPROXY_CONFIGMAP = "deploy/k8s/base/haproxy-configmap.yaml"
K8S_BASE = "deploy/k8s/base"
K8S_OVERLAYS = "deploy/k8s/overlays"
# Overlays that must carry a PodDisruptionBudget and resources for every workload.
PROD_OVERLAYS = ("prod", "monitoring")
READINESS_SERVICES = ("", "shipctl.v1.ShipControl")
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


def check_k8s(docs, known, haproxy, cfg_text, overlay=False):
    """The checks of one rendering, [(file, object)]. In an overlay HAProxy's ring may name more
    replicas than run (the missing pods have no DNS record and stay DOWN)."""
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
            if ordinal >= s["doc"]["spec"].get("replicas", 1) and not disabled and not overlay:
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
        if not overlay:   # the overlays do not change HAProxy's environment
            haproxy_check(haproxy, cfg_text, env, f"{where} environment")
    for x in info.values():
        if x["doc"]["kind"] != "StatefulSet" and x["ship_server"] and \
                x["doc"]["spec"].get("replicas", 1) > 1:
            P.add(f"{x['file']}: {x['doc']['kind']} {x['doc']['metadata']['name']} runs several "
                  f"ship_server replicas without stable names for HAProxy's servers")
    return n_commands


# ---- kustomize --------------------------------------------------------------------------------

def load_yaml_docs(path, label):
    try:
        with open(path) as f:
            return [(label, d) for d in yaml.safe_load_all(f) if d]
    except (OSError, yaml.YAMLError) as e:
        P.add(f"{label}: cannot read: {e}")
        return []


def obj_key(doc):
    return (doc.get("kind"), (doc.get("metadata") or {}).get("name"))


def merge_patch(base, patch):
    """A strategic merge patch, as far as these manifests need it: maps merge, lists of maps
    with a `name` merge by name (containers, env, ports, volumes), other lists are replaced."""
    if isinstance(base, dict) and isinstance(patch, dict):
        out = dict(base)
        for k, v in patch.items():
            if v is None:
                out.pop(k, None)
            else:
                out[k] = merge_patch(base[k], v) if k in base else v
        return out
    if isinstance(base, list) and isinstance(patch, list) and patch and \
            all(isinstance(x, dict) and "name" in x for x in base + patch):
        out = list(base)
        for item in patch:
            at = [i for i, x in enumerate(out) if x["name"] == item["name"]]
            if at:
                out[at[0]] = merge_patch(out[at[0]], item)
            else:
                out.append(item)
        return out
    return patch


def render_kustomization(src, rel, seen=()):
    """[(file, object)] that `kubectl kustomize <rel>` builds, for the fields these files use:
    resources (files and directories), patches (files or inline, strategic merge, their target
    from the patch's kind and name or from `target`), replicas and images."""
    label = rel[len("deploy/k8s/"):] if rel.startswith("deploy/k8s/") else rel
    path = os.path.join(src, rel, "kustomization.yaml")
    if rel in seen:
        P.add(f"{label}: kustomization includes itself")
        return []
    if not os.path.exists(path):
        P.add(f"{label}: no kustomization.yaml")
        return []
    with open(path) as f:
        k = yaml.safe_load(f) or {}
    known_fields = {"apiVersion", "kind", "resources", "patches", "replicas", "images"}
    for field in sorted(set(k) - known_fields):
        P.add(f"{label}/kustomization.yaml: field {field} is not understood by tests/check_deploy.py "
              f"(it renders overlays without kustomize): use {sorted(known_fields)}")
    docs = []
    for r in k.get("resources") or []:
        rpath = os.path.normpath(os.path.join(rel, r))
        full = os.path.join(src, rpath)
        if os.path.isdir(full):
            docs += render_kustomization(src, rpath, seen + (rel,))
        elif os.path.isfile(full):
            docs += load_yaml_docs(full, f"{label}/{r}")
        else:
            P.add(f"{label}/kustomization.yaml: resource {r} does not exist")
    if rel == K8S_BASE:
        listed = {os.path.normpath(r) for r in k.get("resources") or []}
        for fname in sorted(os.listdir(os.path.join(src, rel))):
            if fname.endswith((".yaml", ".yml")) and fname != "kustomization.yaml" and fname not in listed:
                P.add(f"{label}/{fname} is not in {label}/kustomization.yaml's resources")
    keys = {obj_key(d): i for i, (_, d) in enumerate(docs)}
    for patch in k.get("patches") or []:
        if "path" in patch:
            pdocs = load_yaml_docs(os.path.join(src, rel, patch["path"]), f"{label}/{patch['path']}")
        else:
            pdocs = [(f"{label}/kustomization.yaml patch", d)
                     for d in yaml.safe_load_all(patch.get("patch") or "") if d]
        target = patch.get("target") or {}
        for where, pd in pdocs:
            if not isinstance(pd, dict):
                P.add(f"{where}: not a strategic merge patch (a JSON 6902 patch?): "
                      f"tests/check_deploy.py renders strategic merge patches only")
                continue
            key = (target.get("kind", pd.get("kind")), target.get("name", obj_key(pd)[1]))
            if key not in keys:
                P.add(f"{where}: patch targets {key[0]} {key[1]}, which is no resource of {label}")
                continue
            fname, doc = docs[keys[key]]
            body = {k2: v for k2, v in pd.items() if k2 not in ("apiVersion", "kind", "metadata")}
            docs[keys[key]] = (fname, merge_patch(doc, body))
    for r in k.get("replicas") or []:
        hits = [i for i, (_, d) in enumerate(docs) if obj_key(d)[1] == r.get("name")
                and d.get("kind") in ("Deployment", "StatefulSet", "ReplicaSet")]
        if not hits:
            P.add(f"{label}/kustomization.yaml: replicas for {r.get('name')}, which is no workload of {label}")
        for i in hits:
            fname, doc = docs[i]
            docs[i] = (fname, merge_patch(doc, {"spec": {"replicas": r["count"]}}))
    for img in k.get("images") or []:
        used = False
        for i, (fname, doc) in enumerate(docs):
            if doc.get("kind") not in WORKLOAD_KINDS:
                continue
            spec = pod_spec(doc)
            for group in ("initContainers", "containers"):
                for c in spec.get(group) or []:
                    name, tag = image_parts(c.get("image", ""))
                    if name != img["name"]:
                        continue
                    used = True
                    c["image"] = img.get("newName", name) + (
                        "@" + img["digest"] if "digest" in img else ":" + str(img.get("newTag", tag)))
        if not used:
            P.add(f"{label}/kustomization.yaml: images entry {img['name']} matches no container")
    return docs


def kubectl_render(kubectl, src, rel):
    r = subprocess.run([kubectl, "kustomize", os.path.join(src, rel)], capture_output=True,
                       text=True, timeout=60)
    if r.returncode != 0:
        P.add(f"`kubectl kustomize {rel}` fails:\n{r.stdout}{r.stderr}")
        return None
    return [d for d in yaml.safe_load_all(r.stdout) if d]


def image_parts(image):
    """'reg/name:tag' -> ('reg/name', 'tag' or None); a digest counts as a tag."""
    if "@" in image:
        return image.split("@")[0], image.split("@")[1]
    last = image.rsplit("/", 1)[-1]
    if ":" in last:
        return image[:image.rindex(":")], image[image.rindex(":") + 1:]
    return image, None


def project_version(src):
    try:
        with open(os.path.join(src, "CMakeLists.txt")) as f:
            m = re.search(r"project\(\s*\w+\s+VERSION\s+([0-9.]+)", f.read())
    except OSError:
        m = None
    if not m:
        P.add("CMakeLists.txt: no project(... VERSION x.y.z): cannot check the image tags")
    return m.group(1) if m else None


def liveness_service(src):
    """ShipServer::kLivenessService (server/service/ship_server.h)."""
    path = os.path.join(src, "server/service/ship_server.h")
    try:
        with open(path) as f:
            m = re.search(r'kLivenessService\[\]\s*=\s*"([^"]*)"', f.read())
    except OSError:
        m = None
    if not m:
        P.add("server/service/ship_server.h: no kLivenessService: cannot check the liveness probes")
        return None
    return m.group(1)


def probe_service(probe, env):
    """The grpc.health.v1 service a probe asks: grpc.service, or ship_health_probe --service;
    None for a probe of another kind."""
    if "grpc" in probe:
        return str(probe["grpc"].get("service") or "")
    if "exec" in probe:
        argv = [expand_k8s(str(a), env) for a in probe["exec"].get("command") or []]
        binary, args = ship_command(argv)
        if binary == "ship_health_probe":
            value = flag_values(args).get("service", "")
            return "" if value is True else str(value)
    return None


def selects(selector, labels):
    match = (selector or {}).get("matchLabels", selector or {})
    return bool(match) and all(labels.get(k) == v for k, v in match.items())


def check_k8s_policy(docs, render, version, live_service, prod):
    """Probes, drain timing, images, security, PDBs, resources, ServiceMonitors and
    NetworkPolicies of one rendering."""
    configmaps = {d["metadata"]["name"]: d.get("data") or {} for _, d in docs if d.get("kind") == "ConfigMap"}
    workloads = [(f, d) for f, d in docs if d.get("kind") in WORKLOAD_KINDS]
    pdbs = [d for _, d in docs if d.get("kind") == "PodDisruptionBudget"]
    services = [d for _, d in docs if d.get("kind") == "Service"]
    for fname, w in workloads:
        wname = w["metadata"]["name"]
        spec = pod_spec(w)
        pod_sc = spec.get("securityContext") or {}
        labels = pod_labels(w)
        for key, value in ((w.get("metadata") or {}).get("annotations") or {}).items():
            if key.startswith("prometheus.io/"):
                P.add(f"{fname}: {w['kind']} {wname} has annotation {key}: scraping is "
                      f"overlays/monitoring's ServiceMonitors")
        tmeta = (w.get("spec") or {}).get("template", {}).get("metadata") or {}
        for key in (tmeta.get("annotations") or {}):
            if key.startswith("prometheus.io/"):
                P.add(f"{fname}: {w['kind']} {wname} pod annotation {key}: scraping is "
                      f"overlays/monitoring's ServiceMonitors")
        if prod and w["kind"] in ("Deployment", "StatefulSet") and \
                not any(selects((p.get("spec") or {}).get("selector"), labels) for p in pdbs):
            P.add(f"{render}: {w['kind']} {wname} has no PodDisruptionBudget")
        for c in (spec.get("initContainers") or []) + spec.get("containers", []):
            base = f"{fname}: {w['kind']} {wname} container {c['name']}"
            name, tag = image_parts(str(c.get("image", "")))
            if not tag or tag == "latest":
                P.add(f"{base}: image {c.get('image')} is not pinned (give a version tag or a digest)")
            elif os.path.basename(name).startswith("shipctl") and "sha256:" not in tag and tag != version:
                P.add(f"{base}: image {c.get('image')}: the shipctl images are tagged with the project "
                      f"version {version} (CMakeLists.txt)")
            sc = c.get("securityContext") or {}
            if not (sc.get("runAsNonRoot", pod_sc.get("runAsNonRoot"))):
                P.add(f"{base}: not runAsNonRoot")
            if not sc.get("readOnlyRootFilesystem"):
                P.add(f"{base}: no readOnlyRootFilesystem")
            if "ALL" not in ((sc.get("capabilities") or {}).get("drop") or []):
                P.add(f"{base}: capabilities do not drop ALL")
            if prod:
                res = c.get("resources") or {}
                for kind in ("requests", "limits"):
                    for what in ("cpu", "memory"):
                        if what not in (res.get(kind) or {}):
                            P.add(f"{base}: no resources.{kind}.{what} in {render}")
            argv = [str(a) for a in (c.get("command") or []) + (c.get("args") or [])]
            env = container_env(c, configmaps, "default", f"{wname}-0")
            binary, args = ship_command([expand_k8s(a, env) for a in argv])
            if binary != "ship_server":
                continue
            values = flag_values(args)
            ready, live = c.get("readinessProbe"), c.get("livenessProbe")
            if not ready or not live:
                P.add(f"{base}: ship_server needs both a readinessProbe and a livenessProbe")
                continue
            rs, ls = probe_service(ready, env), probe_service(live, env)
            if rs is not None and rs == ls:
                P.add(f"{base}: livenessProbe and readinessProbe ask the same health service "
                      f"'{rs}': a drain would fail liveness (liveness: '{live_service}', readiness: '')")
            else:
                if ls is not None and live_service is not None and ls != live_service:
                    P.add(f"{base}: livenessProbe asks health service '{ls}', ship_server's liveness "
                          f"is '{live_service}'")
                if rs is not None and rs not in READINESS_SERVICES:
                    P.add(f"{base}: readinessProbe asks health service '{rs}', ship_server's readiness "
                          f"is one of {list(READINESS_SERVICES)}")
            startup = c.get("startupProbe")
            if startup and probe_service(startup, env) in READINESS_SERVICES:
                P.add(f"{base}: startupProbe asks readiness: a replica whose store is down would be "
                      f"killed before it finished starting")
            try:
                drain = float(values.get("drain_deadline_s", 5))
            except ValueError:
                P.add(f"{base}: --drain_deadline_s={values.get('drain_deadline_s')} is no number")
                continue
            pre = ((c.get("lifecycle") or {}).get("preStop") or {})
            pre_s = 0.0
            if "sleep" in pre:
                pre_s = float(pre["sleep"].get("seconds", 0))
            elif "exec" in pre:
                cmd = [str(a) for a in pre["exec"].get("command") or []]
                if cmd and os.path.basename(cmd[0]) == "sleep" and len(cmd) == 2:
                    pre_s = float(cmd[1])
            if pre_s <= 0:
                P.add(f"{base}: no preStop sleep: SIGTERM's drain would begin while the endpoints "
                      f"still send calls")
            grace = spec.get("terminationGracePeriodSeconds", 30)
            if not grace > pre_s + drain:
                P.add(f"{base}: terminationGracePeriodSeconds {grace} is not above preStop {pre_s:g} s + "
                      f"--drain_deadline_s {drain:g}: the kubelet would SIGKILL the drain")
            budget = live.get("periodSeconds", 10) * live.get("failureThreshold", 3)
            if budget < pre_s + drain:
                P.add(f"{base}: livenessProbe fails after {budget} s, within preStop {pre_s:g} s + "
                      f"--drain_deadline_s {drain:g} (the drain closes the listener)")
    # ServiceMonitors and NetworkPolicies name ports that exist.
    for fname, d in docs:
        if d.get("kind") == "ServiceMonitor":
            sel = (d.get("spec") or {}).get("selector")
            matched = [s for s in services if selects(sel, s["metadata"].get("labels") or {})]
            if not matched:
                P.add(f"{fname}: ServiceMonitor {d['metadata']['name']} selects no Service")
            for e in (d.get("spec") or {}).get("endpoints") or []:
                for s in matched:
                    if e.get("port") not in [p.get("name") for p in s["spec"].get("ports") or []]:
                        P.add(f"{fname}: ServiceMonitor {d['metadata']['name']} port {e.get('port')} "
                              f"is no port of Service {s['metadata']['name']}")
        if d.get("kind") == "NetworkPolicy":
            sel = (d.get("spec") or {}).get("podSelector")
            matched = [w for _, w in workloads if selects(sel, pod_labels(w))]
            if not matched:
                P.add(f"{fname}: NetworkPolicy {d['metadata']['name']} selects no pod")
            for rule in (d.get("spec") or {}).get("ingress") or []:
                for p in rule.get("ports") or []:
                    for w in matched:
                        if resolve_port(p.get("port"), pod_spec(w).get("containers", [])) is None:
                            P.add(f"{fname}: NetworkPolicy {d['metadata']['name']} port {p.get('port')} "
                                  f"is no container port of {w['metadata']['name']}")
                for peer in rule.get("from") or []:
                    if "podSelector" in peer and "namespaceSelector" not in peer and \
                            not any(selects(peer["podSelector"], pod_labels(w)) for _, w in workloads):
                        P.add(f"{fname}: NetworkPolicy {d['metadata']['name']} admits pods "
                              f"{peer['podSelector']}, which no workload runs")


def check_kustomize(src, known, haproxy, cfg_text, kubectl):
    """Base and every overlay: rendered, then check_k8s and check_k8s_policy on each."""
    version = project_version(src)
    live_service = liveness_service(src)
    if not kubectl:
        print("deploy check: note: no kubectl, overlays rendered by this script only")
    renders = [K8S_BASE]
    overlays_dir = os.path.join(src, K8S_OVERLAYS)
    if os.path.isdir(overlays_dir):
        renders += [os.path.join(K8S_OVERLAYS, o) for o in sorted(os.listdir(overlays_dir))
                    if os.path.isdir(os.path.join(overlays_dir, o))]
    for o in ("prod", "dev"):
        if os.path.join(K8S_OVERLAYS, o) not in renders:
            P.add(f"{K8S_OVERLAYS}/{o} is missing")
    n = 0
    for rel in renders:
        docs = render_kustomization(src, rel)
        label = rel[len("deploy/k8s/"):]
        if kubectl:
            theirs = kubectl_render(kubectl, src, rel)
            if theirs is not None:
                mine = sorted((obj_key(d), json.dumps(d, sort_keys=True)) for _, d in docs)
                ref = sorted((obj_key(d), json.dumps(d, sort_keys=True)) for d in theirs)
                for (key, a), (_, b) in zip(mine, ref):
                    if a != b:
                        P.add(f"{label}: tests/check_deploy.py renders {key[0]} {key[1]} unlike "
                              f"`kubectl kustomize` (extend render_kustomization)")
                if [k for k, _ in mine] != [k for k, _ in ref]:
                    P.add(f"{label}: objects {[k for k, _ in mine]} here, {[k for k, _ in ref]} "
                          f"from `kubectl kustomize`")
        overlay = rel != K8S_BASE
        if overlay:
            docs = [(f"{label}: {f}", d) for f, d in docs]
        n_here = check_k8s(docs, known, haproxy, cfg_text, overlay=overlay)
        if not overlay:
            n += n_here
        check_k8s_policy(docs, label, version, live_service,
                         prod=os.path.basename(rel) in PROD_OVERLAYS)
    return n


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
    ap.add_argument("--kubectl", default=shutil.which("kubectl") or "",
                    help="kubectl whose `kubectl kustomize` must render each overlay as this script "
                         "does (default: kubectl on PATH; empty: this script's rendering only)")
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
    n += check_kustomize(src, known, haproxy, cfg_text, a.kubectl)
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
