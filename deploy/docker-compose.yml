# Three ship_server replicas sharing a Redis session store behind HAProxy, and a simulator that runs
# the paper scenario through HAProxy once the replicas are healthy.
#
#   docker compose -f deploy/docker-compose.yml up --build --abort-on-container-exit
#   docker compose -f deploy/docker-compose.yml cp sim:/var/lib/shipctl/. out/   # report + CSV
#   /usr/bin/python3 sim/plot_run.py --csv out/paper.csv --out_dir out/plots      # plots (host)
#   docker compose -f deploy/docker-compose.yml down            # -v also drops the Redis data
#
# Clients connect to HAProxy (127.0.0.1:50051 on the host); it hashes each call's
# x-shipctl-session header onto r1..r3 (deploy/haproxy/haproxy.cfg, whose defaults are these
# service names). HAProxy's /stats, /metrics and /healthz: 127.0.0.1:8404; each replica's
# /metrics: 127.0.0.1:9465..9467. One server without Redis or HAProxy: deploy/README.md.
# tests/check_deploy.py checks every flag below against the binaries and the ports against
# haproxy.cfg. The runtime image has no Python, so the simulator writes JSON and CSV only.
name: shipctl

# What the three replicas share; each adds its command (--replica_id) and ports.
x-replica: &replica
  image: shipctl:dev
  depends_on:
    redis:
      condition: service_healthy
  # Longer than --drain_deadline_s, so that docker does not SIGKILL a draining server.
  stop_grace_period: 30s
  read_only: true
  # Exit 1 (e.g. the listener failed) or a crash: start again; HAProxy takes it out meanwhile.
  restart: on-failure
  # The image's HEALTHCHECK (ship_health_probe) gates the simulator. It asks readiness (the
  # service "": NOT_SERVING while draining or while Redis is unreachable; deploy/README.md,
  # "Health"), which is what depends_on: service_healthy means.
  healthcheck:
    test: ["CMD", "/usr/local/bin/ship_health_probe", "--server=127.0.0.1:50051", "--timeout_s=2"]
    interval: 5s
    timeout: 5s
    start_period: 5s
    retries: 5

services:
  redis:
    build:
      context: ..
      dockerfile: deploy/redis/Dockerfile
    image: shipctl-redis:dev
    # The session store: append-only file on, fsync on every write; no port on the host.
    command:
      - /usr/bin/redis-server
      - --port
      - "6379"
      - --bind
      - 0.0.0.0
      - --protected-mode
      - "no"  # no password (the store URL has none): the compose network is private
      - --dir
      - /data
      - --appendonly
      - "yes"
      - --appendfsync
      - always
    volumes:
      - redis-data:/data
    read_only: true
    restart: on-failure
    healthcheck:
      test: ["CMD-SHELL", "redis-cli -p 6379 ping | grep -q PONG"]
      interval: 2s
      timeout: 3s
      start_period: 10s
      retries: 5

  r1:
    <<: *replica
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
      - /usr/local/bin/ship_server
      - --listen=0.0.0.0:50051
      - --allow_insecure_remote  # plaintext on the compose network; for TLS see docs/security.md
      - --metrics_listen=0.0.0.0:9464
      - --drain_deadline_s=20
      - --session_store=redis://redis:6379
      - --session_store_timeout_s=0.25
      - --replica_id=r1
    ports:
      - "127.0.0.1:9465:9464"

  r2:
    <<: *replica
    command:
      - /usr/local/bin/ship_server
      - --listen=0.0.0.0:50051
      - --allow_insecure_remote
      - --metrics_listen=0.0.0.0:9464
      - --drain_deadline_s=20
      - --session_store=redis://redis:6379
      - --session_store_timeout_s=0.25
      - --replica_id=r2
    ports:
      - "127.0.0.1:9466:9464"

  r3:
    <<: *replica
    command:
      - /usr/local/bin/ship_server
      - --listen=0.0.0.0:50051
      - --allow_insecure_remote
      - --metrics_listen=0.0.0.0:9464
      - --drain_deadline_s=20
      - --session_store=redis://redis:6379
      - --session_store_timeout_s=0.25
      - --replica_id=r3
    ports:
      - "127.0.0.1:9467:9464"

  haproxy:
    build:
      context: ..
      dockerfile: deploy/haproxy/Dockerfile
    image: shipctl-haproxy:dev
    # The file's defaults (r1:50051 .. r3:50051, checks on 9464) are these services; r4 and r5
    # are disabled spare slots. The variables are documented at its top.
    environment:
      SHIPCTL_HAPROXY_BIND: ":50051"
      SHIPCTL_HAPROXY_MONITOR_BIND: ":8404"
      SHIPCTL_HAPROXY_STATS: /run/haproxy/admin.sock
    volumes:
      - ./haproxy/haproxy.cfg:/etc/haproxy/haproxy.cfg:ro
    tmpfs:
      - /run/haproxy:uid=10003,gid=10003,mode=0750
    ports:
      - "127.0.0.1:50051:50051"
      - "127.0.0.1:8404:8404"
    read_only: true
    restart: on-failure
    # It starts even before the replicas resolve (init-addr none) and takes each into the ring
    # once its health check passes; the simulator waits for the replicas themselves.
    depends_on:
      - r1
      - r2
      - r3

  sim:
    image: shipctl:dev
    depends_on:
      haproxy:
        condition: service_started
      r1:
        condition: service_healthy
      r2:
        condition: service_healthy
      r3:
        condition: service_healthy
    command:
      - /usr/local/bin/ship_sim
      - --server=haproxy:50051
      - --scenario=/usr/local/share/shipctl/scenarios/paper.textproto
      - --report_json=/var/lib/shipctl/paper_report.json
      - --csv=/var/lib/shipctl/paper.csv
    volumes:
      - sim-out:/var/lib/shipctl
    healthcheck:
      disable: true
    restart: "no"

volumes:
  redis-data:
  sim-out:
