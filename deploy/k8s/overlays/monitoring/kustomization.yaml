# prod plus Prometheus scraping by the prometheus-operator (its ServiceMonitor CRD must be
# installed): kubectl apply -k deploy/k8s/overlays/monitoring
# The Prometheus instance must select these ServiceMonitors (its serviceMonitorSelector; many
# installs select the label `release: <name>`: add it below) and run in a namespace labelled
# shipctl.io/monitoring=true (base/networkpolicy.yaml).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../prod
  - servicemonitor.yaml
