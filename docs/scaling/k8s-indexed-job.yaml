# A Kubernetes Indexed Job: pod i gets JOB_COMPLETION_INDEX=i (0 .. completions-1)
# and measures shard i of SHARDS (keep SHARDS equal to completions). Each pod
# appends to its own records file on a shared volume; a restarted pod resumes.
# The image is the repository's Dockerfile:
#   docker build -t shutterscope:latest . && kubectl apply -f docs/scaling/k8s-indexed-job.yaml
# docs/SCALING.md; tests/test_batch.cpp runs the script below with the
# variables Kubernetes sets.
apiVersion: batch/v1
kind: Job
metadata:
  name: shutterscope-batch
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimit: 24
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: shutterscope
          image: shutterscope:latest
          resources:
            requests: {cpu: "4", memory: 8Gi}
          env:
            - name: SHARDS
              value: "8"
            - name: MANIFEST
              value: /data/clips.csv
            - name: OUT
              value: /data/records
            - name: SHUTTERSCOPE_BATCH_ARGS
              value: "--weights /data/raft-small.h5 --threads 4 --timeout 3600"
          command: ["sh", "-c"]
          args:
            - |
              mkdir -p "$OUT"
              exec shutterscope batch "$MANIFEST" --shard "$JOB_COMPLETION_INDEX/$SHARDS" \
                -o "$OUT/records.$JOB_COMPLETION_INDEX.jsonl" --resume $SHUTTERSCOPE_BATCH_ARGS
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: shutterscope-data
