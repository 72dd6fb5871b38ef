# mocap on Debian 12: builds the command-line program from the same package list as the set-up.
#   docker build -f docker/Dockerfile -t mocap .
#   docker run --rm -v "$PWD/out:/out" mocap synth --out /out/capture
FROM debian:12
WORKDIR /src
COPY tools/debian-packages.txt tools/debian-packages.txt
RUN apt-get update -qq \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      $(grep -v '^\s*#' tools/debian-packages.txt | sed '/^\s*$/d') \
 && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DMOCAP_BUILD_TESTS=OFF \
      -DMOCAP_BUILD_BENCHMARKS=OFF \
 && cmake --build build -j "$(nproc)" \
 && install -m 0755 build/bin/mocap /usr/local/bin/mocap
ENTRYPOINT ["mocap"]
CMD ["--help"]
