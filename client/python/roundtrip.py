#!/usr/bin/env python3
"""A motion.v1 client in Python, generated from the repository's .proto files.

Uploads a demonstration, fits it (printing progress), reads the pattern back
and checks it: the API works from another language. Rerunnable: it first
removes what an earlier run stored under the same --name.

    pip install -r client/python/requirements.txt
    python3 client/python/roundtrip.py --server 127.0.0.1:50051

With a token (`authorization: Bearer <token>` on every call) and TLS, and
with a client certificate for a daemon that requires one (mutual TLS):

    python3 client/python/roundtrip.py --server HOST:PORT --token T --ca-cert ca.pem
    python3 client/python/roundtrip.py --server HOST:PORT --ca-cert ca.pem --client-cert c.pem --client-key c.key

Exit status 0 on success; prints one JSON line with what it saw.
"""
import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

from grpc_tools import protoc
import grpc

ROOT = Path(__file__).resolve().parents[2]
PROTO = ROOT / "proto"


def generate(out: Path):
    """Compiles the motion.v1 protos into Python modules under `out`."""
    files = [str(p.relative_to(PROTO)) for p in sorted((PROTO / "motion" / "v1").glob("*.proto"))]
    code = protoc.main(["protoc", f"-I{PROTO}", f"--python_out={out}", f"--grpc_python_out={out}", *files])
    if code != 0:
        raise SystemExit(f"protoc failed with {code}")
    sys.path.insert(0, str(out))


def upload_messages(pb, name, n=5000, dt=0.002, chunk=1000):
    yield pb.UploadDemonstrationRequest(
        header=pb.DemonstrationHeader(name=name, dof_names=["shoulder", "elbow"], tags=["python"], source="roundtrip.py")
    )
    for start in range(0, n, chunk):
        times = [i * dt for i in range(start, min(start + chunk, n))]
        values = []
        for t in times:
            values.append(math.sin(2 * math.pi * 1.25 * t))
            values.append(0.5 * math.cos(2 * math.pi * 1.25 * t) + 0.2 * math.sin(4 * math.pi * 1.25 * t))
        yield pb.UploadDemonstrationRequest(chunk=pb.SampleChunk(times=times, values=values))
    yield pb.UploadDemonstrationRequest(complete=pb.UploadComplete(total_samples=n))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--server", default="127.0.0.1:50051", help="host:port of motiond")
    ap.add_argument("--name", default="python-demo", help="demonstration and library entry to use (replaced)")
    ap.add_argument("--token", default=os.environ.get("MOTION_TOKEN"), help="API token (env MOTION_TOKEN)")
    ap.add_argument("--ca-cert", default=os.environ.get("MOTION_CA_CERT"), help="PEM CA of the server: use TLS (env MOTION_CA_CERT)")
    ap.add_argument("--client-cert", default=os.environ.get("MOTION_CLIENT_CERT"), help="PEM client certificate for mutual TLS (env MOTION_CLIENT_CERT)")
    ap.add_argument("--client-key", default=os.environ.get("MOTION_CLIENT_KEY"), help="PEM key of --client-cert (env MOTION_CLIENT_KEY)")
    args = ap.parse_args()
    if bool(args.client_cert) != bool(args.client_key):
        ap.error("--client-cert and --client-key go together")
    if args.client_cert and not args.ca_cert:
        ap.error("--client-cert needs TLS: give the server's CA with --ca-cert")
    # Every call carries the token, when there is one.
    md = [("authorization", f"Bearer {args.token}")] if args.token else None

    with tempfile.TemporaryDirectory() as tmp:
        generate(Path(tmp))
        from motion.v1 import demonstration_pb2 as dpb, demonstration_pb2_grpc as dgrpc
        from motion.v1 import pattern_pb2 as ppb, pattern_pb2_grpc as pgrpc

        if args.ca_cert:
            read = lambda p: Path(p).read_bytes() if p else None
            creds = grpc.ssl_channel_credentials(
                root_certificates=read(args.ca_cert),
                private_key=read(args.client_key),
                certificate_chain=read(args.client_cert),
            )
            channel = grpc.secure_channel(args.server, creds)
        else:
            channel = grpc.insecure_channel(args.server)
        with channel:
            demos = dgrpc.DemonstrationServiceStub(channel)
            patterns = pgrpc.PatternServiceStub(channel)
            # What an earlier run stored under this name goes first, so a
            # rerun gives the same answer (version 1).
            for remove in (
                lambda: patterns.DeletePattern(ppb.DeletePatternRequest(pattern=ppb.PatternRef(library=args.name), all_versions=True), metadata=md),
                lambda: demos.DeleteDemonstration(dpb.DeleteDemonstrationRequest(name=args.name), metadata=md),
            ):
                try:
                    remove()
                except grpc.RpcError as e:
                    if e.code() != grpc.StatusCode.NOT_FOUND:
                        raise
            info = demos.UploadDemonstration(upload_messages(dpb, args.name), metadata=md).demonstration
            stages = []
            stored = None
            for event in patterns.FitPattern(
                ppb.FitPatternRequest(demonstration=args.name, library=args.name, parameters=ppb.FitParameters(method=ppb.FIT_METHOD_BATCH)),
                metadata=md,
            ):
                if event.HasField("progress"):
                    stages.append(event.progress.stage)
                else:
                    stored = event.pattern
            got = patterns.GetPattern(ppb.GetPatternRequest(pattern=ppb.PatternRef(library=args.name)), metadata=md)
            doc = json.loads(got.pattern_json)
            result = {
                "samples": info.samples,
                "version": stored.version,
                "frequency_hz": stored.frequency_hz,
                "stages": sorted(set(stages)),
                "dof_names": doc["dof_names"],
                "trajectory_nrmse": [d.trajectory_nrmse for d in stored.report.dofs],
            }
            print(json.dumps(result))
            ok = abs(stored.frequency_hz - 1.25) < 0.01 and doc["dof_names"] == ["shoulder", "elbow"]
            return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
