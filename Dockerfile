# Multi-stage build of the reachsynth binary (pure Rust, default features).
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock README.md ./
COPY src ./src
COPY benches ./benches
# The binary embeds the example reachability problems (`reachsynth bench reach`).
COPY examples ./examples
RUN cargo build --release --locked --bin reachsynth

FROM debian:bookworm-slim
COPY --from=build /src/target/release/reachsynth /usr/local/bin/reachsynth
# The service (a later issue) keeps its SQLite database here.
VOLUME ["/data"]
WORKDIR /data
ENTRYPOINT ["reachsynth"]
CMD ["--help"]
