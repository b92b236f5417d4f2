#!/usr/bin/python3
"""Drives hazmapd from Python (Debian's python3-grpcio) to show that the API is
usable from a client that is not C++: health, upload, commit, watch, query."""
import argparse
import hashlib
import os
import pathlib
import subprocess
import sys
import tempfile
import time

parser = argparse.ArgumentParser()
parser.add_argument("--hazmapd", required=True)
parser.add_argument("--hazmap", required=True)
parser.add_argument("--stubs", required=True)
args = parser.parse_args()
sys.path.insert(0, args.stubs)

import grpc  # noqa: E402
import importlib.util  # noqa: E402

# The stubs' grpc/health/v1 would shadow the grpc package: load the module by path.
_spec = importlib.util.spec_from_file_location(
    "health_pb2", os.path.join(args.stubs, "grpc/health/v1/health_pb2.py"))
health_pb2 = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(health_pb2)
from hazmap.v1 import common_pb2, job_pb2, job_pb2_grpc, map_pb2, map_pb2_grpc  # noqa: E402
from hazmap.v1 import session_pb2, session_pb2_grpc  # noqa: E402

failures = 0


def check(cond, what):
    global failures
    print(("ok   " if cond else "FAIL ") + what)
    failures += 0 if cond else 1


with tempfile.TemporaryDirectory() as tmp:
    tmp = pathlib.Path(tmp)
    subprocess.run([args.hazmap, "sample", "--out", str(tmp / "s"), "--frames", "3"],
                   check=True, capture_output=True)
    token = "py-secret"
    (tmp / "tokens").write_text("uploader %s python\n" % hashlib.sha256(token.encode()).hexdigest())
    server = subprocess.Popen([args.hazmapd, "--data-dir", str(tmp / "data"), "--listen",
                               "127.0.0.1:0", "--port-file", str(tmp / "port"), "--tokens-file",
                               str(tmp / "tokens"), "--log-format", "json"],
                              stderr=open(tmp / "log", "w"))
    try:
        for _ in range(500):
            if (tmp / "port").exists():
                break
            time.sleep(0.02)
        port = int((tmp / "port").read_text())
        channel = grpc.insecure_channel("127.0.0.1:%d" % port)
        auth = [("authorization", "Bearer " + token)]

        check_health = channel.unary_unary(
            "/grpc.health.v1.Health/Check",
            request_serializer=health_pb2.HealthCheckRequest.SerializeToString,
            response_deserializer=health_pb2.HealthCheckResponse.FromString)
        health = check_health(health_pb2.HealthCheckRequest(), timeout=5)
        check(health.status == health_pb2.HealthCheckResponse.SERVING, "health SERVING")

        sessions = session_pb2_grpc.SessionServiceStub(channel)
        try:
            sessions.ListSessions(session_pb2.ListSessionsRequest(), timeout=5)
            check(False, "no token is refused")
        except grpc.RpcError as e:
            check(e.code() == grpc.StatusCode.UNAUTHENTICATED, "no token -> UNAUTHENTICATED")

        root = tmp / "s"
        files = sorted(p for p in root.rglob("*") if p.is_file())
        start = session_pb2.StartUploadRequest(files=[
            session_pb2.ManifestFile(path=str(p.relative_to(root)), size_bytes=p.stat().st_size,
                                     sha256=hashlib.sha256(p.read_bytes()).hexdigest())
            for p in files])
        started = sessions.StartUpload(start, metadata=auth, timeout=10)

        def chunks():
            first = True
            for p in files:
                data = p.read_bytes()
                for off in range(0, len(data), 256 * 1024):
                    yield session_pb2.UploadChunk(upload_id=started.upload_id if first else "",
                                                  path=str(p.relative_to(root)), offset=off,
                                                  data=data[off:off + 256 * 1024])
                    first = False

        status = sessions.UploadFiles(chunks(), metadata=auth, timeout=60)
        check(status.received_bytes == status.total_bytes and all(f.complete for f in status.files),
              "all %d files received and verified" % len(status.files))
        commit = sessions.CommitUpload(session_pb2.CommitUploadRequest(upload_id=started.upload_id),
                                       metadata=auth, timeout=30)
        jobs = job_pb2_grpc.JobServiceStub(channel)
        last = None
        for job in jobs.WatchJob(job_pb2.WatchJobRequest(job_id=commit.job_id), metadata=auth,
                                 timeout=120):
            last = job
        check(last is not None and last.state == "succeeded", "job succeeded")

        session = sessions.GetSession(session_pb2.GetSessionRequest(session_id=commit.session_id),
                                      metadata=auth, timeout=5)
        check(session.map.available and session.map.point_count > 0,
              "map has %d points" % session.map.point_count)
        box = common_pb2.Region(aabb=common_pb2.AxisAlignedBox(
            min_m=common_pb2.Vec3(x=-1, y=-1, z=-1), max_m=common_pb2.Vec3(x=9, y=6, z=4)))
        n = 0
        for chunk in map_pb2_grpc.MapServiceStub(channel).PointsInRegion(
                map_pb2.PointsInRegionRequest(session_id=commit.session_id, region=box),
                metadata=auth, timeout=30):
            n += len(chunk.xyz_m) // 3
        check(n == session.map.point_count, "PointsInRegion streamed all %d points" % n)
        try:
            list(map_pb2_grpc.MapServiceStub(channel).PointsInRegion(
                map_pb2.PointsInRegionRequest(session_id="nope", region=box), metadata=auth,
                timeout=5))
            check(False, "unknown session is refused")
        except grpc.RpcError as e:
            check(e.code() == grpc.StatusCode.NOT_FOUND, "unknown session -> NOT_FOUND")
    finally:
        server.terminate()
        server.wait(timeout=20)

print("%d passed, %d failed" % (7 - failures, failures) if failures else "python client: all checks passed")
sys.exit(1 if failures else 0)
