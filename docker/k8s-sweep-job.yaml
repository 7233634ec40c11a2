# vmp sweep on Kubernetes: one Indexed Job runs the shards in parallel (shard I of N in the pod
# with completion index I), a second Job merges their summaries. See docker/README-sweep.md.
#
#   kubectl create configmap vmp-sweep-inputs \
#       --from-file=examples/t1r2_demanding.csv --from-file=examples/t1r2_harsh.csv
#   kubectl apply -f docker/k8s-sweep-job.yaml -l vmp-sweep=setup
#   kubectl apply -f docker/k8s-sweep-job.yaml -l vmp-sweep=run
#   kubectl wait --for=condition=complete job/vmp-sweep --timeout=2h
#   kubectl apply -f docker/k8s-sweep-job.yaml -l vmp-sweep=merge
#   kubectl wait --for=condition=complete job/vmp-sweep-merge --timeout=10m
#   kubectl logs job/vmp-sweep-merge        # the table and the --find-min answer
#
# The shard count N appears three times below — `completions`, `parallelism` (may be lower) and
# the SHARDS value — plus once per file in the merge's argument list; change them together
# (`vmp sweep merge` refuses a gap, so a mismatch cannot go unnoticed).
---
apiVersion: v1
kind: ConfigMap
metadata:
  name: vmp-sweep-file
  labels: {vmp-sweep: setup}
data:
  # The sweep: examples/t1r2_torque.sweep.toml, with the base config taken from the image.
  t1r2_torque.sweep.toml: |
    base = "/config/t1r2.toml"
    inputs = ["t1r2_demanding.csv", "t1r2_harsh.csv"]
    mode = "grid"
    [[vary]]
    path = "actuators.torque_peak"
    from = 100
    to = 500
    step = 25
---
# Where the shards write and the merge reads: one volume every pod mounts. ReadWriteMany when the
# pods may land on different nodes (NFS, CephFS, EFS, Azure Files, …); set storageClassName to
# such a class of your cluster.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: vmp-sweep-out
  labels: {vmp-sweep: setup}
spec:
  accessModes: [ReadWriteMany]
  # storageClassName: nfs-client
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: vmp-sweep
  labels: {vmp-sweep: run}
spec:
  completionMode: Indexed
  completions: 4              # N shards
  parallelism: 4              # pods at once (≤ N)
  backoffLimitPerIndex: 1     # a failed shard is retried once (Kubernetes ≥ 1.29; else backoffLimit)
  maxFailedIndexes: 0
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels: {vmp-sweep: run}
    spec:
      restartPolicy: Never
      securityContext:
        runAsUser: 65532       # the image's user
        runAsGroup: 65532
        fsGroup: 65532         # so that it may write to the output volume
      containers:
        - name: sweep
          image: vmp:latest
          imagePullPolicy: IfNotPresent
          env:
            # JOB_COMPLETION_INDEX (0 … N−1) is set by the Job controller in every pod.
            - name: SHARDS
              value: "4"       # = completions
          command: ["/vmp"]
          # The image has no shell: Kubernetes expands $(VAR) itself.
          args:
            - sweep
            - /sweep/t1r2_torque.sweep.toml
            - --shard
            - $(JOB_COMPLETION_INDEX)/$(SHARDS)
            - --output
            - /out/part-$(JOB_COMPLETION_INDEX).csv
            - --no-timing      # shards then merge to exactly what one machine would write
            - --quiet
          resources:
            requests: {cpu: "2", memory: 256Mi}
            limits: {cpu: "2", memory: 1Gi}   # vmp sweep uses every CPU it is given
          volumeMounts:
            - {name: sweep, mountPath: /sweep, readOnly: true}
            - {name: out, mountPath: /out}
      volumes:
        - name: sweep          # the sweep file and its inputs in one directory
          projected:
            sources:
              - configMap: {name: vmp-sweep-file}
              - configMap: {name: vmp-sweep-inputs}
        - name: out
          persistentVolumeClaim: {claimName: vmp-sweep-out}
---
# The final step: join the shard summaries (checks they belong to one sweep, orders the rows by
# variant, refuses a missing or repeated shard) and print the answer. Apply it once the Job above
# is complete.
apiVersion: batch/v1
kind: Job
metadata:
  name: vmp-sweep-merge
  labels: {vmp-sweep: merge}
spec:
  backoffLimit: 0
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels: {vmp-sweep: merge}
    spec:
      restartPolicy: Never
      securityContext: {runAsUser: 65532, runAsGroup: 65532, fsGroup: 65532}
      containers:
        - name: merge
          image: vmp:latest
          imagePullPolicy: IfNotPresent
          command: ["/vmp"]
          args:
            - sweep
            - merge
            - /out/part-0.csv
            - /out/part-1.csv
            - /out/part-2.csv
            - /out/part-3.csv
            - --output
            - /out/all.csv
            - --find-min
            - actuators.torque_peak
            - --where
            - saturated_pct < 1
          volumeMounts:
            - {name: out, mountPath: /out}
      volumes:
        - name: out
          persistentVolumeClaim: {claimName: vmp-sweep-out}
