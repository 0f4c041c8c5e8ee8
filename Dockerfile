# soilbin serve in a container: build the binary, then run it as a non-root user with the
# data directory (job store and results) on a volume.
#
#   docker build -t soilbin .
#   docker run -p 8080:8080 -v soilbin-data:/data -e SOILBIN_TOKENS="TOKEN=OWNER,..." soilbin
#
# Inside the container the service listens on 0.0.0.0, so it needs API tokens
# (SOILBIN_TOKENS, or --tokens FILE on a mounted file); without them it refuses to start
# unless `--allow-anonymous` is appended to the command.

FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY examples ./examples
COPY static ./static
COPY api ./api
RUN cargo build --release --locked --bin soilbin \
    && cp target/release/soilbin /usr/local/bin/soilbin

FROM debian:12-slim
RUN groupadd --system --gid 10001 soilbin \
    && useradd --system --no-log-init --uid 10001 --gid 10001 --create-home soilbin \
    && mkdir -p /data \
    && chown 10001:10001 /data
COPY --from=build /usr/local/bin/soilbin /usr/local/bin/soilbin
USER 10001:10001
VOLUME ["/data"]
EXPOSE 8080
ENTRYPOINT ["/usr/local/bin/soilbin", "serve", "--addr", "0.0.0.0:8080", "--data-dir", "/data"]
