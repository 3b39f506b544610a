# kubectl apply -k deploy/k8s   (or kubectl apply -f on each file, in
# this order). Set the image you built and pushed with `images:` in an
# overlay, or edit statefulset.yaml.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: motion
resources:
  - namespace.yaml
  - configmap.yaml
  - service.yaml
  - statefulset.yaml
