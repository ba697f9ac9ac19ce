# Actor hosts: each pod runs `hive actors`, 4 actor processes under a local supervisor, which join the
# learner's run through the Service `hive-learner` (learner.yaml); run id, config and weights come from
# the learner. More actors: `kubectl scale deployment/hive-actors --replicas=N`. See docs/cluster.md.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: hive-actors
  labels:
    app.kubernetes.io/name: hive
    app.kubernetes.io/component: actors
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: hive
      app.kubernetes.io/component: actors
  template:
    metadata:
      labels:
        app.kubernetes.io/name: hive
        app.kubernetes.io/component: actors
    spec:
      # `hive actors` fails within seconds while no run is there; the pod restarts (with back-off) and
      # joins when the learner is up, or rejoins after it came back.
      restartPolicy: Always
      # the image's `hive` user; fsGroup makes the volumes writable for it
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      terminationGracePeriodSeconds: 30
      containers:
        - name: actors
          image: hive:latest
          # the image built by deploy/container/Containerfile; push it to your registry and name it here
          imagePullPolicy: IfNotPresent
          args: ["actors", "--connect", "tcp/hive-learner:7447", "--count", "4"]
          resources:
            requests:
              cpu: "4"
              memory: 512Mi
            limits:
              memory: 1Gi
          volumeMounts:
            - name: shm
              mountPath: /dev/shm
      volumes:
        # At least `hive config shm /opt/hive/configs/cartpole-ppo.toml --actors 4` bytes, what 4 local
        # actor processes of this config would need (checked by deploy/tests/deploy_files.rs).
        - name: shm
          emptyDir:
            medium: Memory
            sizeLimit: 64Mi
