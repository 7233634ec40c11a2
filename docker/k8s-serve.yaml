# vmp serve on Kubernetes: one pod serving the T3R3 behind vmp's protocol (the image's
# config/container.toml), its live view, /metrics and /health.
#
#   kubectl apply -f docker/k8s-serve.yaml
#   kubectl rollout status deployment/vmp
#   kubectl port-forward service/vmp 7480:7480     # then open http://localhost:7480/
#
# The probes are the daemon's own GET /health: 200 while the physics thread ticks and every
# transport is bound, 503 otherwise (a stopped worker, a daemon shutting down).
#
# What the port promises under abuse (docs/web.md, "Under abuse"): connections that send no
# request head never keep /health out, and one source holds at most 16 connections, so another
# host's flood of idle, slow or re-opened connections costs a probe milliseconds, not an answer
# (measured on loopback: every probe 200, the slowest a few hundred ms on a loaded 2-core
# machine). The probes are set so that a short burst of slow answers cannot take the pod out or
# restart it, while a real failure (503: the physics stopped, shutting down) still acts fast:
# - timeoutSeconds 3: well above the slowest answer seen under a flood, so a slow answer is
#   not a failure;
# - readiness failureThreshold 2 every 5 s: out of the Service after 5-10 s of failures (a 503
#   at shutdown still takes it out within one period of the second failure), never on one
#   lost probe: leaving the Service stops the controller traffic and the watchdog parks;
# - liveness failureThreshold 6 every 10 s: restarted only after a minute of failures, far
#   longer than any burst, while a stopped physics thread (503 every probe) is still restarted.
#
# /metrics is Prometheus' text format; the annotations below are what the common
# `kubernetes-pods` scrape job reads (a Prometheus Operator user writes a PodMonitor instead).
#
# Real-time notes (README, "vmp serve"): a CPU *limit* throttles the physics thread (a CFS
# quota stalls it for the rest of each period), so this example requests a whole CPU and sets
# no limit; busy pacing (`pacing = "busy"`) wants that CPU to itself.
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: vmp
  labels: {app: vmp}
spec:
  replicas: 1                 # one platform: a host commands one controller
  strategy: {type: Recreate}  # never two daemons at once
  selector:
    matchLabels: {app: vmp}
  template:
    metadata:
      labels: {app: vmp}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "7480"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM parks the platform first (shutdown_timeout_s, 30 s by default).
      terminationGracePeriodSeconds: 35
      securityContext:
        runAsNonRoot: true
        runAsUser: 65532
        runAsGroup: 65532
      containers:
        - name: vmp
          image: vmp:latest
          imagePullPolicy: IfNotPresent
          args: ["serve", "--config", "/config/container.toml"]
          ports:
            - {name: vmp-udp, containerPort: 7400, protocol: UDP}
            - {name: vmp-tcp, containerPort: 7400, protocol: TCP}
            - {name: http, containerPort: 7480, protocol: TCP}
          readinessProbe:
            httpGet: {path: /health, port: http}
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
          livenessProbe:
            httpGet: {path: /health, port: http}
            initialDelaySeconds: 5
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 6
          resources:
            requests: {cpu: "1", memory: 64Mi}
            limits: {memory: 256Mi}
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
---
apiVersion: v1
kind: Service
metadata:
  name: vmp
  labels: {app: vmp}
spec:
  selector: {app: vmp}
  ports:
    - {name: vmp-udp, port: 7400, targetPort: vmp-udp, protocol: UDP}
    - {name: vmp-tcp, port: 7400, targetPort: vmp-tcp, protocol: TCP}
    - {name: http, port: 7480, targetPort: http, protocol: TCP}
