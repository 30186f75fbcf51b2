# A ship_server and a simulator running the paper scenario against it.
#
#   docker compose -f deploy/docker-compose.yml up --build --abort-on-container-exit
#   docker compose -f deploy/docker-compose.yml cp sim:/var/lib/shipctl/. out/   # report + CSV
#   /usr/bin/python3 sim/plot_run.py --csv out/paper.csv --out_dir out/plots      # plots (host)
#
# The runtime image has no Python, so the simulator writes JSON and CSV only; plot on the host.
name: shipctl

services:
  server:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: shipctl:dev
    command:
      - /usr/local/bin/ship_server
      - --listen=0.0.0.0:50051
      - --allow_insecure_remote  # plaintext on the compose network; for TLS see docs/security.md
      - --metrics_listen=0.0.0.0:9464
      - --drain_deadline_s=20
    ports:
      - "127.0.0.1:50051:50051"
      - "127.0.0.1:9464:9464"
    # Longer than --drain_deadline_s, so that docker does not SIGKILL a draining server.
    stop_grace_period: 30s
    read_only: true
    # The image's HEALTHCHECK (ship_health_probe) gates the simulator.
    healthcheck:
      test: ["CMD", "/usr/local/bin/ship_health_probe", "--server=127.0.0.1:50051", "--timeout_s=2"]
      interval: 5s
      timeout: 5s
      start_period: 5s
      retries: 5

  sim:
    image: shipctl:dev
    depends_on:
      server:
        condition: service_healthy
    command:
      - /usr/local/bin/ship_sim
      - --server=server:50051
      - --scenario=/usr/share/shipctl/scenarios/paper.textproto
      - --report_json=/var/lib/shipctl/paper_report.json
      - --csv=/var/lib/shipctl/paper.csv
    volumes:
      - sim-out:/var/lib/shipctl
    healthcheck:
      disable: true
    restart: "no"

volumes:
  sim-out:
