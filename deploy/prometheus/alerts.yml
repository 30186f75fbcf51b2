# Alert rules for ship_server (its /metrics: server/service/metrics.h). Load them with
# `rule_files: [alerts.yml]`; the replica-down rule expects the scrape job to be named `shipctl`.
# deploy/README.md ("Metrics, dashboards and alerts") says what each alert means and what to do.
# Checked by `promtool check rules` and against a live server's exposition
# (tests/check_metrics_contract.py).
groups:
  - name: shipctl
    rules:
      - alert: ShipctlSolverFallbacks
        # Fresh replies that kept the previous input or whose solve did not reach OPTIMAL.
        expr: sum by (instance) (rate(shipctl_solver_failures_total[5m])) > 0
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: MPC solves failing or falling back"
          description: >-
            {{ $value | humanize }} replies/s on {{ $labels.instance }} over the last 5 min fell
            back to the previous input or ended with an infeasible or iteration-limited solve,
            for 10 min. Ships are steered on stale inputs.

      - alert: ShipctlStepTimeHigh
        # 10 % of 0.1 s, the shortest controller sample time of the shipped vessels (Otter USV),
        # and the p99 target of docs/performance.md for 10 Hz vessels. The controller plans as if
        # its input applied at the start of the sample; the step time plus the network round
        # trip delays it, and past ~10 % of the sample time that delay is no longer small against
        # the vessel's response. A fleet of slower vessels only (Ta = 0.5 s, 1 s) can raise the
        # threshold in proportion (50 ms, 100 ms).
        expr: >-
          histogram_quantile(0.99,
            sum by (instance, le) (rate(shipctl_step_duration_seconds_bucket[5m]))) > 0.01
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: step time p99 above 10 ms"
          description: >-
            The 99th percentile of the server time per control cycle on {{ $labels.instance }}
            is {{ $value | humanizeDuration }} (threshold 10 ms = 10 % of a 0.1 s sample time),
            for 10 min.

      - alert: ShipctlRequestsShed
        # Refused with RESOURCE_EXHAUSTED: over --max_streams, --max_inflight_steps or a
        # principal's quota (deadline_expired is DEADLINE_EXCEEDED and is left out).
        expr: >-
          sum by (instance, reason) (
            rate(shipctl_requests_shed_total{reason!="deadline_expired"}[5m])) > 0
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: requests shed ({{ $labels.reason }})"
          description: >-
            {{ $labels.instance }} refuses {{ $value | humanize }} requests/s with
            RESOURCE_EXHAUSTED, reason {{ $labels.reason }}, for 5 min.

      - alert: ShipctlStoreErrors
        expr: sum by (instance) (rate(shipctl_store_ops_total{result="error"}[5m])) > 0
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: session store round trips failing"
          description: >-
            {{ $value | humanize }} session store operations/s fail on {{ $labels.instance }}
            (5 min). Steps whose state cannot be stored are answered UNAVAILABLE.

      - alert: ShipctlStoreDown
        expr: shipctl_store_up == 0
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: session store unreachable"
          description: >-
            The last round trip from {{ $labels.instance }} to the session store failed, for
            1 min. The replica cannot store steps: its sessions' clients get UNAVAILABLE.

      - alert: ShipctlNoStepsWhileSessionsExist
        # `unless`, not `and ... == 0`: a server that never stepped has no steps series at all.
        expr: >-
          sum by (instance) (shipctl_active_sessions) > 0
          unless sum by (instance) (rate(shipctl_steps_total[2m])) > 0
        for: 2m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: sessions but no steps"
          description: >-
            {{ $labels.instance }} holds {{ $value }} sessions but answered no step in the last
            4 min. Its clients stopped (or cannot reach it); the idle reaper closes the sessions
            after --idle_timeout_s.

      - alert: ShipctlReplicaDown
        expr: up{job="shipctl"} == 0
        for: 2m
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: ship_server not scraped"
          description: >-
            Prometheus could not scrape {{ $labels.instance }} for 2 min: the replica is down
            or its --metrics_listen port is unreachable.
