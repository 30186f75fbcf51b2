# Redis for the shipctl session store: Debian 12's redis-server (7.0), the version the cluster tests
# run against, on debian:bookworm-slim as the shipctl image is; non-root (uid 10002), data in /data.
#
#   docker build -f deploy/redis/Dockerfile -t shipctl-redis:dev .     # context: the repository root
#
# The default command turns the append-only file on and fsyncs every write (--appendfsync always):
# a session's state that a replica has stored survives a Redis restart. It listens on every
# interface without a password (the session store URL has none): keep it on a private network.
FROM debian:bookworm-slim
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
RUN apt-get update \
 && apt-get install -y --no-install-recommends redis-server tini \
 && rm -rf /var/lib/apt/lists/* \
 && install -d -o 10002 -g 10002 -m 0750 /data
USER 10002:10002
WORKDIR /data
VOLUME /data
EXPOSE 6379
STOPSIGNAL SIGTERM
# PONG only once the AOF is loaded (LOADING before).
HEALTHCHECK --interval=5s --timeout=3s --start-period=10s --retries=3 \
  CMD ["/bin/sh", "-c", "redis-cli -p 6379 ping | grep -q PONG"]
ENTRYPOINT ["/usr/bin/tini", "--"]
CMD ["/usr/bin/redis-server", "--port", "6379", "--bind", "0.0.0.0", "--protected-mode", "no", \
     "--dir", "/data", "--appendonly", "yes", "--appendfsync", "always"]
