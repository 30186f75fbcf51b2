# A Prometheus for the compose deployment (docker-compose.yml): scrapes the replicas r1..r3 on
# their --metrics_listen port and loads the alert rules. From the host instead of the compose
# network, the same replicas are 127.0.0.1:9465..9467. The job must be called `shipctl`: the rule
# ShipctlReplicaDown uses it. Checked by `promtool check config` (tests/run_metrics_contract_test.sh).
global:
  scrape_interval: 15s
  evaluation_interval: 15s

rule_files:
  - alerts.yml

scrape_configs:
  - job_name: shipctl
    metrics_path: /metrics
    static_configs:
      - targets: ["r1:9464", "r2:9464", "r3:9464"]
