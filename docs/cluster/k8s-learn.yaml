# A sweep of `footfall-sim learn` as a Kubernetes indexed Job: pod i (0-based) learns part i+1
# of N of the seeds into /results/shards/<i+1> on a shared volume. When the Job completes, join
# the parts in a pod that mounts the same volume:
#
#   footfall-sim merge /results/shards/* --out /results/merged
#
# completions, parallelism and the N of --shard K/N must agree.
apiVersion: batch/v1
kind: Job
metadata:
  name: footfall-learn
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: learn
          image: footfall-sim:latest
          command:
            - sh
            - -c
            - >-
              footfall-sim learn --seeds 20 --trials 150 --no-plots --no-robustness
              --shard $((JOB_COMPLETION_INDEX + 1))/4
              --out /results/shards/$((JOB_COMPLETION_INDEX + 1))
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: footfall-results
