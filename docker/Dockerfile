# One image for every role: coordinator (default), worker, and the command-line queries.
#   docker build -f docker/Dockerfile -t evoadapt .
#   docker run -p 50051:50051 -v evoadapt-data:/data evoadapt
FROM rust:1-slim-bookworm AS build
# jemalloc, the binary's allocator, is built from C sources with make, which the slim image lacks.
RUN apt-get update && apt-get install -y --no-install-recommends make && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin evoadapt

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home-dir /data evoadapt && mkdir -p /data && chown evoadapt /data
COPY --from=build /src/target/release/evoadapt /usr/local/bin/evoadapt
USER evoadapt
WORKDIR /data
VOLUME /data
EXPOSE 50051
ENTRYPOINT ["evoadapt"]
CMD ["coordinator", "--db", "/data/evoadapt.db", "--listen", "0.0.0.0:50051"]
