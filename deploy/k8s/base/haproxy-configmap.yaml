# Generated from deploy/haproxy/haproxy.cfg by tests/check_deploy.py --update_haproxy_configmap;
# edit that file, not this one (the check fails when the two differ).
apiVersion: v1
kind: ConfigMap
metadata:
  name: shipctl-haproxy
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: haproxy
data:
  haproxy.cfg: |
    # HAProxy 2.6 in front of the ship_server replicas: gRPC (HTTP/2 cleartext) end to end, each call
    # routed by a consistent hash of its x-shipctl-session header, so that every call about a session
    # reaches the replica its id hashes to (that replica loads the session from the Redis store when it
    # does not hold it). Calls without the header (CreateSession, ListSessions, health) go round robin.
    #
    # One file for docker compose, Kubernetes (its ConfigMap is a verbatim copy: tests/check_deploy.py
    # fails when they differ, `--update_haproxy_configmap` rewrites it) and tests/cluster/. The
    # addresses come from environment variables; an unset variable takes the default after the '-'
    # (the compose service names); a set but empty one stays empty.
    #
    #   SHIPCTL_HAPROXY_BIND          where clients connect (h2c)                  default :50051
    #   SHIPCTL_HAPROXY_STATS         runtime API socket (admin level)             default /run/haproxy/admin.sock
    #   SHIPCTL_HAPROXY_MONITOR_BIND  HTTP: /stats page, /metrics (HAProxy's own   no default: not served
    #                                 Prometheus exporter), /healthz (200 while HAProxy runs)
    #   SHIPCTL_HAPROXY_PID           pid file                                     no default: none
    #   SHIPCTL_R1_ADDR .. R5_ADDR    replica K's gRPC address HOST:PORT           default rK:50051
    #                                 (ship_server --listen); names are resolved again at run time
    #   SHIPCTL_R1_METRICS_PORT .. R5 replica K's --metrics_listen port, where     default 9464
    #                                 the health check goes
    #
    # r1..r3 serve from the start; r4 and r5 are spare slots, declared disabled, for scaling out
    # without a reload (the runtime API, e.g. socat - UNIX:/run/haproxy/admin.sock):
    #   set server shipctl/r4 addr 10.0.0.14 port 50051    (when SHIPCTL_R4_ADDR is not right yet)
    #   set server shipctl/r4 check-port 9464
    #   set server shipctl/r4 state ready
    # and for scaling in: `set server shipctl/rK state maint`, then stop the replica. A permanent
    # change: edit the server lines here (drop "disabled").
    #
    # Validate: haproxy -c -f deploy/haproxy/haproxy.cfg   (tests/check_deploy.py does, with each
    # deployment's variables).
    #
    # Health: HAProxy sends HTTP/1.1 GET /metrics to each replica's metrics port every 500 ms; two
    # failures (about 1 s) take it out of the ring, one success puts it back. A replica out of the
    # ring has its sessions rehashed onto the others; when it returns they hash back to it.

    global
        log stdout format raw local0 info
        stats socket "${SHIPCTL_HAPROXY_STATS-/run/haproxy/admin.sock}" mode 600 level admin expose-fd listeners
        stats timeout 30s
    .if defined(SHIPCTL_HAPROXY_PID)
        pidfile "${SHIPCTL_HAPROXY_PID}"
    .endif
        # On a soft stop or a reload, the old process serves its open streams for at most this long
        # (below Kubernetes' 30 s grace period); a Control stream cut then reconnects and reaches the
        # same replica.
        hard-stop-after 25s

    resolvers dns
        # Docker's embedded DNS, the cluster DNS in Kubernetes, the host's resolver in tests.
        parse-resolv-conf
        resolve_retries 3
        timeout resolve 1s
        timeout retry 1s
        # A replica's name that stops resolving (container or pod gone) takes it out after 5 s;
        # the health check usually has done so already.
        hold nx 5s
        hold timeout 5s
        hold refused 5s
        hold other 5s
        hold valid 5s

    defaults
        mode http
        log global
        option httplog
        option dontlognull
        timeout connect 1s
        # Control streams are long-lived (one per vessel, a step every few 100 ms): the client and
        # server timeouts bound the silence on a connection, not the life of a call. ship_server closes
        # a connection idle for --max_connection_idle_s (300 s), which stays below these.
        timeout client 10m
        timeout server 10m
        timeout tunnel 1h
        timeout client-fin 30s
        timeout server-fin 30s
        timeout http-request 10s
        timeout http-keep-alive 10m
        timeout queue 2s
        timeout check 400ms

    frontend shipctl
        bind "${SHIPCTL_HAPROXY_BIND-:50051}" proto h2
        default_backend shipctl

    backend shipctl
        balance hdr(x-shipctl-session)
        hash-type consistent
        # Retried only when the connection to a replica failed, before any byte of the call was sent:
        # a Step that reached a replica is never replayed on another one. Each retry goes to another
        # replica (redispatch on every retry), which then loads the session from the store.
        retry-on conn-failure
        retries 3
        option redispatch 1
        # The check: HTTP/1.1 GET /metrics on the replica's metrics port ("check port" on each server
        # line). Its connection speaks h1 while the calls speak h2: "http-check connect proto h1"
        # (HAProxy 2.6 does not carry check-proto over from default-server).
        option httpchk GET /metrics HTTP/1.1
        http-check connect proto h1
        http-check send hdr Host shipctl-haproxy
        http-check expect status 200
        # init-addr last,libc,none: HAProxy starts even when a replica's name does not resolve yet;
        # the server stays out of the ring until it does.
        default-server proto h2 resolvers dns resolve-prefer ipv4 init-addr last,libc,none
        server r1 "${SHIPCTL_R1_ADDR-r1:50051}" check port "${SHIPCTL_R1_METRICS_PORT-9464}" inter 500ms fall 2 rise 1
        server r2 "${SHIPCTL_R2_ADDR-r2:50051}" check port "${SHIPCTL_R2_METRICS_PORT-9464}" inter 500ms fall 2 rise 1
        server r3 "${SHIPCTL_R3_ADDR-r3:50051}" check port "${SHIPCTL_R3_METRICS_PORT-9464}" inter 500ms fall 2 rise 1
        server r4 "${SHIPCTL_R4_ADDR-r4:50051}" check port "${SHIPCTL_R4_METRICS_PORT-9464}" inter 500ms fall 2 rise 1 disabled
        server r5 "${SHIPCTL_R5_ADDR-r5:50051}" check port "${SHIPCTL_R5_METRICS_PORT-9464}" inter 500ms fall 2 rise 1 disabled

    .if defined(SHIPCTL_HAPROXY_MONITOR_BIND)
    frontend monitor
        bind "${SHIPCTL_HAPROXY_MONITOR_BIND}"
        mode http
        http-request set-log-level silent
        monitor-uri /healthz
        http-request use-service prometheus-exporter if { path /metrics }
        stats enable
        stats uri /stats
        stats refresh 5s
    .endif
