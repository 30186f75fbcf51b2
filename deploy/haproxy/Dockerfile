# HAProxy in front of the ship_server replicas: Debian 12's haproxy (2.6), the version that
# tests/check_deploy.py validates deploy/haproxy/haproxy.cfg with and the cluster tests run; on
# debian:bookworm-slim as the shipctl image is, non-root (uid 10003).
#
#   docker build -f deploy/haproxy/Dockerfile -t shipctl-haproxy:dev .   # context: the repository root
#
# The configuration is baked in (compose and Kubernetes mount the same file over it); its
# variables (the replicas' addresses, ...) are documented at its top. /run/haproxy holds the
# runtime API socket: mount a tmpfs or emptyDir there when the root filesystem is read-only.
FROM debian:bookworm-slim
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
RUN apt-get update \
 && apt-get install -y --no-install-recommends haproxy \
 && rm -rf /var/lib/apt/lists/* \
 && install -d -o 10003 -g 10003 -m 0750 /run/haproxy
COPY deploy/haproxy/haproxy.cfg /etc/haproxy/haproxy.cfg
USER 10003:10003
# 50051: gRPC (h2c) to the replicas; 8404: /stats, /metrics, /healthz.
EXPOSE 50051 8404
# Master-worker (-W): SIGUSR2 reloads the configuration, SIGUSR1 stops softly (open streams
# finish, for at most hard-stop-after).
STOPSIGNAL SIGUSR1
ENTRYPOINT ["/usr/sbin/haproxy", "-W", "-db", "-f", "/etc/haproxy/haproxy.cfg"]
