# Several daemons, one PostgreSQL: `kubectl apply -k deploy/fleet/k8s`
# (after the `motion-postgres` Secret, see postgres.yaml).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - namespace.yaml
  - postgres.yaml
  - daemonset.yaml
