# `kubectl apply -k deploy/k8s`: the learner (Job, Service, run volume) and the actor pods.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - learner.yaml
  - actors.yaml
