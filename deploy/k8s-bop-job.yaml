# A Kubernetes Indexed Job of `softpose bop` shards: pod I of N refines shard I/N. Each shard is
# a pure function of (dataset, shard, seed and flags), so the pods need no coordinator; a pod
# that is restarted resumes from its progress file on the shared volume.
#
#     docker build -f deploy/Dockerfile -t REGISTRY/softpose:latest . && docker push ...
#     kubectl apply -f deploy/k8s-bop-job.yaml
#     # when it completes, on the volume:
#     softpose bop-merge /results/shard-*.csv --out /results/softpose_ycbv-test.csv
#
# Change completions and parallelism together with SHARDS, the image, the volume claims and
# the flags. For a GPU, add `nvidia.com/gpu: 1` to the limits (the NVIDIA device plugin mounts
# the driver; without it lavapipe renders on the CPU).
apiVersion: batch/v1
kind: Job
metadata:
  name: softpose-bop
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: bop
          image: REGISTRY/softpose:latest
          env:
            - name: SHARDS
              value: "8"
          command: ["/bin/sh", "-c"]
          args:
            - >-
              exec softpose bop --dataset /data --split test
              --shard "${JOB_COMPLETION_INDEX}/${SHARDS}"
              --out "/results/shard-$(printf %04d "${JOB_COMPLETION_INDEX}").csv"
              --sampler mala --seed 0
          resources:
            requests: { cpu: "4", memory: 8Gi }
            limits: { memory: 8Gi }
          volumeMounts:
            - { name: data, mountPath: /data, readOnly: true }
            - { name: results, mountPath: /results }
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: bop-dataset }
        - name: results
          persistentVolumeClaim: { claimName: softpose-results }
