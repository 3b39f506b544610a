# The fleet's namespace (the same as deploy/k8s uses).
apiVersion: v1
kind: Namespace
metadata:
  name: motion
  labels:
    app.kubernetes.io/part-of: motion
