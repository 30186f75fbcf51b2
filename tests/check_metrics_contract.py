#!/usr/bin/python3
"""Checks ship_server's /metrics exposition against what deploy/ expects of it.

  check_metrics_contract.py --scrape FILE [--scrape FILE ...] --dashboard JSON --rules YAML
                            [--promtool PATH]

Each scrape (the body of GET /metrics) must
  - parse as the Prometheus text format (and pass `promtool check metrics` with --promtool),
  - have no NaN value and only shipctl_* and process_* series (no library-internal ones such as
    prometheus-cpp's exposer_*),
  - carry shipctl_build_info{version,git} = 1 and the standard process_* metrics.
Every metric name in the dashboard's PromQL (panel targets, template variables) and in the alert
rules' expressions that starts with shipctl_, process_ or grpc_ must be one the scrapes export:
a family, or a histogram's _bucket/_sum/_count, or a summary's _sum/_count. The rules must each
have `for:`, a severity label and summary and description annotations.

Prints one line per problem and exits 1 if there are any. Standard library only.
"""
import argparse
import json
import math
import re
import subprocess
import sys

PROCESS_METRICS = ("process_cpu_seconds_total", "process_resident_memory_bytes",
                   "process_open_fds", "process_max_fds", "process_start_time_seconds",
                   "process_threads")
OUR_PREFIXES = ("shipctl_", "process_")
CHECKED_PREFIXES = ("shipctl_", "process_", "grpc_")
NAME = r"[a-zA-Z_:][a-zA-Z0-9_:]*"
SAMPLE = re.compile(r"^(" + NAME + r")(\{(.*)\})?\s+(\S+)(\s+-?\d+)?$")
LABEL = re.compile(r'(' + NAME + r')="((?:[^"\\]|\\.)*)"\s*,?\s*')


def parse_exposition(text, where, problems):
    """{family: type} and [(name, labels, value)] of one scrape."""
    types, samples = {}, []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        if line.startswith("#"):
            parts = line.split(None, 3)
            if len(parts) >= 4 and parts[1] == "TYPE":
                types[parts[2]] = parts[3].strip()
            continue
        m = SAMPLE.match(line)
        if not m:
            problems.append(f"{where}:{number}: not a sample line: {line!r}")
            continue
        name, _, label_text, value = m.group(1), m.group(2), m.group(3) or "", m.group(4)
        labels = dict(LABEL.findall(label_text))
        try:
            v = float(value)
        except ValueError:
            problems.append(f"{where}:{number}: {name}: value {value!r} is not a number")
            continue
        if math.isnan(v):
            problems.append(f"{where}:{number}: {name}{{{label_text}}} is NaN")
        samples.append((name, labels, v))
    return types, samples


def check_scrape(text, where, promtool, problems):
    types, samples = parse_exposition(text, where, problems)
    for name in sorted(set(types) | {s[0] for s in samples}):
        if not name.startswith(OUR_PREFIXES):
            problems.append(f"{where}: {name} is not a shipctl_ or process_ series "
                            "(library-internal series must not be exported)")
    builds = [s for s in samples if s[0] == "shipctl_build_info"]
    if len(builds) != 1:
        problems.append(f"{where}: {len(builds)} shipctl_build_info samples, want 1")
    else:
        _, labels, value = builds[0]
        if value != 1 or not labels.get("version") or not labels.get("git"):
            problems.append(f"{where}: shipctl_build_info must be 1 with non-empty version and "
                            f"git labels: {labels} {value}")
    names = {s[0] for s in samples}
    for name in PROCESS_METRICS:
        if name not in names:
            problems.append(f"{where}: no {name}")
    if promtool:
        run = subprocess.run([promtool, "check", "metrics"], input=text, text=True,
                             capture_output=True)
        if run.returncode != 0:
            problems.append(f"{where}: promtool check metrics failed: "
                            f"{(run.stdout + run.stderr).strip()}")
    return types, names


def exported_names(types, names):
    """Every name a query may use: families, their samples, histogram/summary suffixes."""
    out = set(types) | set(names)
    for family, kind in types.items():
        if kind == "histogram":
            out |= {family + "_bucket", family + "_sum", family + "_count"}
        elif kind == "summary":
            out |= {family + "_sum", family + "_count"}
    return out


def metric_names(promql):
    """Names starting with a checked prefix: identifiers not called as functions, outside
    string literals (label values, Grafana legend text)."""
    stripped = re.sub(r'"(?:[^"\\]|\\.)*"|\'(?:[^\'\\]|\\.)*\'', '""', promql)
    found = set()
    for m in re.finditer(r"(?<![a-zA-Z0-9_:$])(" + NAME + r")(?=\s*(.?))", stripped):
        name, following = m.group(1), m.group(2)
        if name.startswith(CHECKED_PREFIXES) and following != "(":
            found.add(name)
    return found


def dashboard_queries(path, problems):
    """[(where, promql)] of a Grafana dashboard: panel targets (rows' too) and variables."""
    try:
        with open(path) as f:
            dash = json.load(f)
    except (OSError, ValueError) as e:
        problems.append(f"{path}: {e}")
        return []
    if not any(i.get("name") == "DS_PROMETHEUS" for i in dash.get("__inputs", [])):
        problems.append(f"{path}: no DS_PROMETHEUS in __inputs")
    out = []

    def walk_panels(panels):
        for p in panels:
            walk_panels(p.get("panels", []))
            if p.get("type") == "row":
                continue
            title = p.get("title", "?")
            if (p.get("datasource") or {}).get("uid") != "${DS_PROMETHEUS}":
                problems.append(f"{path}: panel '{title}': datasource is not ${{DS_PROMETHEUS}}")
            targets = p.get("targets", [])
            if not targets:
                problems.append(f"{path}: panel '{title}' has no query")
            for t in targets:
                out.append((f"{path}: panel '{title}'", t.get("expr", "")))

    walk_panels(dash.get("panels", []))
    for v in dash.get("templating", {}).get("list", []):
        query = v.get("query")
        if isinstance(query, dict):
            query = query.get("query", "")
        for q in (query, v.get("definition")):
            if isinstance(q, str) and q:
                out.append((f"{path}: variable '{v.get('name', '?')}'", q))
    return out


def rule_blocks(path, problems):
    """The `- alert:` blocks of a rules file as (name, [lines]); YAML read line by line
    (the file's own layout: one rule a list item, block scalars for long values)."""
    try:
        with open(path) as f:
            lines = f.read().splitlines()
    except OSError as e:
        problems.append(f"{path}: {e}")
        return []
    blocks, current = [], None
    for line in lines:
        m = re.match(r"^\s*- (alert|record):\s*(\S+)", line)
        if m:
            current = (m.group(2), [line])
            blocks.append(current)
        elif current is not None:
            current[1].append(line)
    if not blocks:
        problems.append(f"{path}: no rules")
    return blocks


def rule_value(lines, key):
    """The value of `key:` in a block: inline, quoted, or a `|`/`>` block scalar."""
    for i, line in enumerate(lines):
        m = re.match(r"^(\s*)(?:- )?" + key + r":\s*(.*)$", line)
        if not m:
            continue
        indent, rest = len(m.group(1)), m.group(2).strip()
        if rest and rest[0] in "|>":
            body = []
            for follow in lines[i + 1:]:
                if follow.strip() and len(follow) - len(follow.lstrip()) <= indent:
                    break
                body.append(follow.strip())
            return " ".join(body).strip()
        if len(rest) >= 2 and rest[0] == rest[-1] and rest[0] in "'\"":
            rest = rest[1:-1]
        return rest
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    ap.add_argument("--scrape", action="append", required=True)
    ap.add_argument("--dashboard", required=True)
    ap.add_argument("--rules", required=True)
    ap.add_argument("--promtool")
    args = ap.parse_args()
    problems = []

    types, names = {}, set()
    for path in args.scrape:
        with open(path) as f:
            t, n = check_scrape(f.read(), path, args.promtool, problems)
        types.update(t)
        names |= n
    exported = exported_names(types, names)

    queries = dashboard_queries(args.dashboard, problems)
    for name, lines in rule_blocks(args.rules, problems):
        where = f"{args.rules}: rule {name}"
        expr = rule_value(lines, "expr")
        if not expr:
            problems.append(f"{where}: no expr")
            continue
        queries.append((where, expr))
        if lines[0].lstrip().startswith("- alert:"):
            for key in ("for", "severity", "summary", "description"):
                if not rule_value(lines, key):
                    problems.append(f"{where}: no {key}")

    for where, promql in queries:
        for name in sorted(metric_names(promql)):
            if name not in exported:
                problems.append(f"{where}: {name} is not a metric ship_server exports")

    for p in problems:
        print(p)
    if problems:
        return 1
    print(f"metrics contract: {len(args.scrape)} scrapes, {len(types)} families, "
          f"{len(queries)} queries checked")
    return 0


if __name__ == "__main__":
    sys.exit(main())
