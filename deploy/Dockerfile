# Built by deploy/build-image.sh from the binary and the libraries it links; no base image.
FROM scratch
COPY rootfs/ /
ENV RUST_LOG=info
ENTRYPOINT ["/mag"]
