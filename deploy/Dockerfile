# shipctl: ship_server (+ ship_health_probe, ship_client, ship_sim, ship_identify) on debian:bookworm-slim.
#
#   docker build -f deploy/Dockerfile -t shipctl:dev .        # context: the repository root
#   docker run --rm -p 127.0.0.1:50051:50051 -p 127.0.0.1:9464:9464 shipctl:dev
#
# The default command listens on 0.0.0.0 in plaintext (--allow_insecure_remote): keep the port on
# a private network, or mount certificates and a tokens file and pass --tls_cert/--tls_key/
# --tokens_file (docs/security.md; the HEALTHCHECK then needs ship_health_probe --tls_ca=...).
# scripts/image-test.sh checks the same runtime package list and user without Docker.

# ---- builder ------------------------------------------------------------------------------------
FROM debian:bookworm AS builder
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
WORKDIR /src
# The package list first, so that the dependency layer is cached across source changes.
COPY scripts/install-deps.sh scripts/
RUN scripts/install-deps.sh --build && rm -rf /var/lib/apt/lists/*
# Only the sources (no build/ or out/ directories of a developer's tree).
COPY CMakeLists.txt ./
COPY proto proto
COPY control control
COPY common common
COPY config config
COPY session session
COPY server server
COPY client client
COPY sim sim
COPY bench bench
COPY tests tests
COPY scripts scripts
# The top CMakeLists.txt configures the Debian package (deploy/debian) as well.
COPY deploy/debian deploy/debian
COPY LICENSE CHANGELOG.md ./
# Neither tests nor benchmarks: GoogleTest and Google Benchmark are not needed. The runtime
# component is the binaries (/usr/local/bin) and the scenario and vessel files
# (/usr/local/share/shipctl/).
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
      -DSHIPCTL_BUILD_BENCH=OFF \
 && cmake --build /build \
 && DESTDIR=/out cmake --install /build --prefix /usr/local --component runtime --strip

# ---- runtime ------------------------------------------------------------------------------------
FROM debian:bookworm-slim
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# Runtime libraries only, from the one list that scripts/image-test.sh also uses.
COPY deploy/runtime-packages.txt /tmp/runtime-packages.txt
RUN apt-get update \
 && sed -e 's/#.*//' /tmp/runtime-packages.txt \
    | xargs apt-get install -y --no-install-recommends \
 && rm -rf /var/lib/apt/lists/* /tmp/runtime-packages.txt
RUN groupadd --gid 10001 shipctl \
 && useradd --uid 10001 --gid 10001 --no-create-home --home-dir /nonexistent \
      --shell /usr/sbin/nologin shipctl \
 && install -d -o 10001 -g 10001 /var/lib/shipctl
COPY --from=builder /out/ /
USER 10001:10001
WORKDIR /var/lib/shipctl
# 50051: gRPC (shipctl.v1.ShipControl, grpc.health.v1.Health); 9464: Prometheus /metrics.
EXPOSE 50051 9464
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=10s --timeout=5s --start-period=5s --retries=3 \
  CMD ["/usr/local/bin/ship_health_probe", "--server=127.0.0.1:50051", "--timeout_s=2"]
# tini reaps zombies and forwards SIGTERM to ship_server, which then drains (NOT_SERVING, finishes
# calls for --drain_deadline_s) and exits 0.
ENTRYPOINT ["/usr/bin/tini", "--"]
CMD ["/usr/local/bin/ship_server", "--listen=0.0.0.0:50051", "--allow_insecure_remote", \
     "--metrics_listen=0.0.0.0:9464"]
