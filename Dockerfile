# reachsynth service image: build the release binary, run it on a slim base.
#   docker build -t reachsynth .
#   docker run --rm -v reachsynth-data:/data reachsynth reachsynth token create --name admin --role admin
#   docker run -p 8080:8080 -v reachsynth-data:/data reachsynth
# It listens on every interface, so requests need a bearer token (auth = "tokens"; the first
# command prints one; api/service.md "Access control").
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
# lib.rs embeds README.md; the binary embeds config/, migrations/ and the example problems.
COPY Cargo.toml Cargo.lock README.md ./
COPY src src
COPY migrations migrations
COPY config config
COPY examples examples
COPY benches benches
RUN cargo build --release --locked --bin reachsynth

FROM debian:bookworm-slim
RUN useradd --system --home /data reachsynth && mkdir -p /data && chown reachsynth /data
COPY --from=build /src/target/release/reachsynth /usr/local/bin/reachsynth
USER reachsynth
ENV REACHSYNTH_LISTEN=0.0.0.0:8080 \
    REACHSYNTH_AUTH=tokens \
    REACHSYNTH_DATA_DIR=/data \
    REACHSYNTH_LOG_FORMAT=json
VOLUME /data
EXPOSE 8080
CMD ["reachsynth", "serve"]
