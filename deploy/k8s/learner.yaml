# The learner: `hive train` with 2 local actor processes (shared memory) and the Zenoh endpoint that the
# actor pods join (actors.yaml), behind the Service `hive-learner`. See docs/cluster.md.
#
# A Job, not a Deployment: `hive train` ends when the run's budget is spent, and a Deployment would start
# a new run each time it exits. The learner's own crashes are the supervisor's to handle inside the pod.
apiVersion: v1
kind: Service
metadata:
  name: hive-learner
  labels:
    app.kubernetes.io/name: hive
    app.kubernetes.io/component: learner
spec:
  selector:
    app.kubernetes.io/name: hive
    app.kubernetes.io/component: learner
  ports:
    - name: zenoh
      protocol: TCP
      port: 7447
      targetPort: zenoh
---
# Run directories (config, metrics.csv, checkpoints, summary.json) outlive the pod, for --resume and plots.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: hive-runs
  labels:
    app.kubernetes.io/name: hive
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: hive-learner
  labels:
    app.kubernetes.io/name: hive
    app.kubernetes.io/component: learner
spec:
  # A failed run is resumed by hand (`hive train --resume`), not started afresh.
  backoffLimit: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: hive
        app.kubernetes.io/component: learner
    spec:
      restartPolicy: Never
      # the image's `hive` user; fsGroup makes the volumes writable for it
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      # SIGTERM first: the learner writes a stop checkpoint before it exits.
      terminationGracePeriodSeconds: 120
      containers:
        - name: learner
          image: hive:latest
          # the image built by deploy/container/Containerfile; push it to your registry and name it here
          imagePullPolicy: IfNotPresent
          args: ["train", "/opt/hive/configs/cartpole-ppo.toml", "--actors", "2", "--listen", "tcp/0.0.0.0:7447", "--remote-actors", "8"]
          ports:
            - name: zenoh
              containerPort: 7447
              protocol: TCP
          resources:
            # the learner and its 2 actor processes; /dev/shm (medium Memory) counts against the limit
            requests:
              cpu: "3"
              memory: 1Gi
            limits:
              memory: 2Gi
          volumeMounts:
            - name: shm
              mountPath: /dev/shm
            - name: runs
              mountPath: /var/lib/hive
      volumes:
        # At least `hive config shm /opt/hive/configs/cartpole-ppo.toml --actors 2` bytes (checked by
        # deploy/tests/deploy_files.rs); the container runtime's default /dev/shm is 64 MiB.
        - name: shm
          emptyDir:
            medium: Memory
            sizeLimit: 64Mi
        - name: runs
          persistentVolumeClaim:
            claimName: hive-runs
