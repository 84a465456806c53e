# softpose in a container: the release binary, Mesa's software Vulkan (lavapipe) for machines
# without a GPU, and the Vulkan loader, which finds a GPU driver the host mounts in (NVIDIA's
# container toolkit does with --gpus all / the device plugin). Build from the repository root:
#
#     docker build -f deploy/Dockerfile -t softpose .
#
# The shipped network (assets/posenet) is read from /opt/softpose/assets at run time.

FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release -p softpose-cli --locked

FROM debian:bookworm-slim
RUN apt-get update \
 && apt-get install -y --no-install-recommends mesa-vulkan-drivers libvulkan1 ca-certificates \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/target/release/softpose /usr/local/bin/softpose
# The binary finds the shipped network beside the source tree it was built from (/src); keep
# the assets at that path.
COPY --from=build /src/assets /src/assets
ENV XDG_RUNTIME_DIR=/tmp/runtime
RUN mkdir -p /tmp/runtime && chmod 700 /tmp/runtime
WORKDIR /work
ENTRYPOINT ["softpose"]
CMD ["--help"]
