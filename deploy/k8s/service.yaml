# Two Services for the one motiond pod:
# - `motiond`: the address clients use, motiond.motion.svc:50051 (gRPC,
#   plain HTTP/2 unless TLS is configured) and :9464 (Prometheus text at
#   /metrics, no access control: reachable from the cluster network only,
#   never exposed outside it);
# - `motiond-headless`: the StatefulSet's governing Service, which gives
#   the pod its stable name motiond-0.motiond-headless.motion.svc.
apiVersion: v1
kind: Service
metadata:
  name: motiond
  namespace: motion
  labels:
    app.kubernetes.io/name: motiond
    app.kubernetes.io/part-of: motion
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: motiond
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c
    - name: metrics
      port: 9464
      targetPort: metrics
      protocol: TCP
      appProtocol: http
---
apiVersion: v1
kind: Service
metadata:
  name: motiond-headless
  namespace: motion
  labels:
    app.kubernetes.io/name: motiond
    app.kubernetes.io/part-of: motion
spec:
  clusterIP: None
  # The pod's DNS name exists while it starts (migrations on a large
  # database), so an operator can reach it before it is ready.
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: motiond
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c
