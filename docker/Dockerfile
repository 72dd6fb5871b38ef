# mocap serve on Debian 12, built from the same package list as tools/setup.sh.
#   docker build -f docker/Dockerfile -t mocap .
#   docker run --rm -p 50051:50051 -v mocap-data:/data mocap
# The server's token is in /data/tokens (created on first start): 
#   docker run --rm -v mocap-data:/data --entrypoint cat mocap /data/tokens
FROM debian:12 AS build
WORKDIR /src
COPY tools/debian-packages.txt tools/debian-packages.txt
RUN apt-get update -qq \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      $(grep -v '^\s*#' tools/debian-packages.txt | sed '/^\s*$/d') \
 && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DMOCAP_BUILD_TESTS=OFF \
      -DMOCAP_BUILD_BENCHMARKS=OFF \
 && cmake --build build -j "$(nproc)" --target mocap \
 && install -m 0755 build/bin/mocap /usr/local/bin/mocap

FROM debian:12 AS runtime
# The shared libraries `mocap` links (the -dev packages of the build stage pull these in).
RUN apt-get update -qq \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      libopencv-core406 libopencv-imgproc406 libopencv-imgcodecs406 libopencv-videoio406 \
      libopencv-calib3d406 libopencv-video406 libopencv-features2d406 libopencv-flann406 \
      libopencv-dnn406 libembree3-3 libceres3 libopenmesh1 libtinygltf2d libgmp10 libmpfr6 \
      libgrpc++1.51 libgrpc29 libprotobuf32 libsqlite3-0 libarchive13 libssl3 libgomp1 \
      ca-certificates \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /usr/local/bin/mocap /usr/local/bin/mocap
RUN useradd --system --home /data mocap && mkdir -p /data /captures && chown mocap /data
USER mocap
VOLUME ["/data"]
EXPOSE 50051
ENTRYPOINT ["mocap", "serve", "--listen", "0.0.0.0:50051", "--data-dir", "/data"]
