#!/usr/bin/env bash
# Real processes: `mocap serve` on a loopback port running the real pipeline on a small synthetic
# capture. End to end (submit, watch, fetch, compared with `mocap hull` and `mocap run` on the
# same capture), a SIGKILL in the middle of a job and a restart (the job completes once, with
# whole files), a second, independent client in Python (grpcio, stubs generated from the .proto
# at test time), batch processing of a folder of captures, and TLS.
#   service_process_test.sh MOCAP_BINARY PROTO_DIR SCRATCH_DIR
set -euo pipefail
MOCAP=$1
PROTO_DIR=$2
WORK=$3
rm -rf "$WORK" && mkdir -p "$WORK"
cd "$WORK"
fail() { echo "FAIL: $*" >&2; exit 1; }
SERVER_PID=
cleanup() { [ -n "$SERVER_PID" ] && kill -9 "$SERVER_PID" 2>/dev/null || true; }
trap cleanup EXIT

"$MOCAP" synth --out captures/walk --frames 3 --cameras 4 --resolution 256 --focal 110 >/dev/null
# A longer one for the crash, so that the job is still running when it is killed.
"$MOCAP" synth --out captures/long --frames 12 --cameras 4 --resolution 256 --focal 110 >/dev/null

start_server() {
  rm -f port
  "$MOCAP" serve --listen 127.0.0.1:0 --data-dir data --port-file port --workers 1 \
    --capture-root "$WORK/captures" >>serve.log 2>&1 &
  SERVER_PID=$!
  for _ in $(seq 1 100); do [ -s port ] && break; sleep 0.1; done
  [ -s port ] || fail "the server did not start: $(cat serve.log)"
  export MOCAP_SERVER=127.0.0.1:$(cat port)
  export MOCAP_TOKEN=$(awk '!/^#/ {print $1; exit}' data/tokens)
}

# 1. End to end: upload, watch, fetch; the same hulls as `mocap hull` computes directly.
start_server
ID=$("$MOCAP" submit captures/walk --kind hulls 2>/dev/null)
"$MOCAP" watch "$ID" 2>/dev/null || fail "watch $ID"
"$MOCAP" fetch "$ID" --out fetched >/dev/null || fail "fetch $ID"
"$MOCAP" hull captures/walk --out direct >/dev/null 2>&1 || fail "mocap hull"
for f in direct/hulls/*.ply; do
  cmp -s "$f" "fetched/hulls/$(basename "$f")" || fail "hull $(basename "$f") differs from mocap hull's"
done
[ "$(ls fetched/hulls | wc -l)" = "$(ls direct/hulls | wc -l)" ] || fail "hull count differs"
echo "end to end: $(ls fetched/hulls | wc -l) hulls identical to mocap hull's"

# 2. SIGKILL in the middle of a job (once its log shows the second of 12 hulls done); the
# restarted server runs it again to completion, once.
ID2=$("$MOCAP" submit captures/long --kind hulls --idempotency-key crash 2>/dev/null)
for _ in $(seq 1 600); do
  grep -q "hull .* frame 1$" "data/jobs/$ID2/job.log" 2>/dev/null && break; sleep 0.05
done
grep -q "hull .* frame 1$" "data/jobs/$ID2/job.log" || fail "job $ID2 made no progress"
grep -q "succeeded" "data/jobs/$ID2/job.log" && fail "job $ID2 ended before the kill"
kill -9 "$SERVER_PID"; wait "$SERVER_PID" 2>/dev/null || true
start_server
"$MOCAP" watch "$ID2" 2>/dev/null || fail "the interrupted job did not complete"
[ "$("$MOCAP" jobs 2>/dev/null | grep -c "$ID2")" = 1 ] || fail "job $ID2 lost or duplicated"
ID3=$("$MOCAP" submit captures/long --kind hulls --idempotency-key crash 2>/dev/null)
[ "$ID3" = "$ID2" ] || fail "the idempotency key gave a new job after the restart"
"$MOCAP" fetch "$ID2" --out crashed >/dev/null || fail "fetch $ID2"
find data/jobs -name '*.tmp*' | grep -q . && fail "temporary files left: $(find data/jobs -name '*.tmp*')"
"$MOCAP" hull captures/long --out direct_long >/dev/null 2>&1 || fail "mocap hull of the long capture"
for f in direct_long/hulls/*.ply; do
  cmp -s "$f" "crashed/hulls/$(basename "$f")" || fail "hull $(basename "$f") after the crash differs"
done
[ "$(ls crashed/hulls | wc -l)" = 12 ] || fail "$(ls crashed/hulls | wc -l) hulls after the crash, not 12"
grep -q "attempt 2" "crashed/job.log" || fail "the job log does not show the second attempt"
echo "crash: job $ID2 completed after SIGKILL, once, with whole files"

# 3. A Python grpcio client, with stubs generated from the project's .proto now. Debian's
# packages install into the system interpreter, which another python3 on PATH may not see.
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
if $PY -c "import grpc, grpc_tools" 2>/dev/null; then
  mkdir -p py
  # Debian's grpc_tools bundles a protoc too old for proto3 `optional`: the system protoc with
  # gRPC's Python plugin generates the same stubs; grpc_tools is the fallback.
  if [ -x /usr/bin/grpc_python_plugin ]; then
    protoc -I "$PROTO_DIR" -I /usr/include --python_out=py --grpc_out=py \
      --plugin=protoc-gen-grpc=/usr/bin/grpc_python_plugin "$PROTO_DIR/mocap/v1/capture_service.proto"
  else
    $PY -m grpc_tools.protoc -I "$PROTO_DIR" --python_out=py --grpc_python_out=py \
      "$PROTO_DIR/mocap/v1/capture_service.proto"
  fi
  PYTHONPATH=py $PY - "$MOCAP_SERVER" "$MOCAP_TOKEN" "$WORK/captures/walk" <<'PY'
import sys, grpc
from mocap.v1 import capture_service_pb2 as pb, capture_service_pb2_grpc as rpc
address, token, capture = sys.argv[1:]
stub = rpc.CaptureServiceStub(grpc.insecure_channel(address))
md = [("authorization", "Bearer " + token)]
try:
    stub.ListJobs(pb.ListJobsRequest())
    sys.exit("FAIL: a call without a token was answered")
except grpc.RpcError as e:
    assert e.code() == grpc.StatusCode.UNAUTHENTICATED, e.code()
job = stub.SubmitJob(pb.SubmitJobRequest(capture=pb.CaptureSource(server_path=capture),
                                         kind=pb.HULLS, display_name="python"), metadata=md)
states = [ev.job.state for ev in stub.WatchJob(pb.WatchJobRequest(id=job.id), metadata=md)]
assert states[-1] == pb.SUCCEEDED, states
assert pb.RUNNING in states, states
print("python client: job", job.id, "watched through", len(states), "events to SUCCEEDED")
PY
else
  echo "python client: skipped (python3-grpcio and python3-grpc-tools not installed)"
fi

# 4. A MOTION job (the full `mocap run`) end to end: the fetched result folder is the one
# `mocap run` writes for the same capture.
START=$(date +%s.%N)
ID4=$("$MOCAP" submit captures/walk --kind motion --fit-frames 2 --wait --out motion \
  2>/dev/null) || fail "the motion job failed: $(cat motion/job.log 2>/dev/null)"
END=$(date +%s.%N)
"$MOCAP" run captures/walk --out run_direct --fit-frames 2 >/dev/null 2>&1 || fail "mocap run"
for f in body.glb motion.glb motion.bvh joints.json body.obj fit.json; do
  [ -s "motion/$f" ] || fail "the motion job's $f is missing"
done
cmp -s motion/joints.json run_direct/joints.json || fail "joints.json differs from mocap run's"
cmp -s motion/motion.bvh run_direct/motion.bvh || fail "motion.bvh differs from mocap run's"
echo "motion job: ${ID4%%$'\n'*} in $(awk "BEGIN {printf \"%.1f\", $END - $START}") s, joints.json and motion.bvh identical to mocap run's"

# 5. Batch: every capture under a root submitted once; a second run submits nothing new.
mkdir -p batch/site1 batch/site2
cp -r captures/walk batch/site1/take1
cp -r captures/walk batch/site2/take2
"$MOCAP" batch batch --kind hulls --out batch_out >batch1.out 2>&1 || fail "batch: $(cat batch1.out)"
[ -s batch_out/site1/take1/report.json ] || fail "batch did not fetch site1/take1: $(cat batch1.out)"
[ -s batch_out/site2/take2/report.json ] || fail "batch did not fetch site2/take2"
BEFORE=$("$MOCAP" jobs 2>/dev/null | wc -l)
"$MOCAP" batch batch --kind hulls --out batch_out >batch2.out 2>&1 || fail "batch again: $(cat batch2.out)"
AFTER=$("$MOCAP" jobs 2>/dev/null | wc -l)
[ "$BEFORE" = "$AFTER" ] || fail "the second batch run submitted new jobs ($BEFORE -> $AFTER lines)"
echo "batch: 2 captures done, a second run submitted nothing new"

# 6. SIGTERM drains and exits 0.
kill -TERM "$SERVER_PID"; wait "$SERVER_PID" || fail "mocap serve exited non-zero on SIGTERM"
SERVER_PID=

# 7. TLS: with a certificate the server speaks TLS only; a client trusting it is answered, a
# plaintext client is not.
if command -v openssl >/dev/null; then
  openssl req -x509 -newkey rsa:2048 -nodes -keyout key.pem -out cert.pem -days 1 \
    -subj /CN=localhost -addext "subjectAltName=IP:127.0.0.1,DNS:localhost" >/dev/null 2>&1 ||
    fail "openssl could not make a certificate"
  rm -f port
  "$MOCAP" serve --listen 127.0.0.1:0 --data-dir data_tls --port-file port --workers 1 \
    --tls-cert cert.pem --tls-key key.pem >>serve_tls.log 2>&1 &
  SERVER_PID=$!
  for _ in $(seq 1 100); do [ -s port ] && break; sleep 0.1; done
  [ -s port ] || fail "the TLS server did not start: $(cat serve_tls.log)"
  TLS_TOKEN=$(awk '!/^#/ {print $1; exit}' data_tls/tokens)
  "$MOCAP" jobs --server 127.0.0.1:$(cat port) --token "$TLS_TOKEN" --tls --tls-ca cert.pem \
    >/dev/null 2>&1 || fail "a TLS client trusting the certificate was not answered"
  if "$MOCAP" jobs --server 127.0.0.1:$(cat port) --token "$TLS_TOKEN" >/dev/null 2>&1; then
    fail "a plaintext client was answered by the TLS server"
  fi
  kill -TERM "$SERVER_PID"; wait "$SERVER_PID" || true
  SERVER_PID=
  echo "tls: answered over TLS, refused in plaintext"
else
  echo "tls: skipped (openssl not installed)"
fi
echo "all passed"
