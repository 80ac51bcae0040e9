# One image for every role of a fleet, the router included; the role is the command (see
# docker-compose.yml, made by `flexmlfd compose`; its secrets by `flexmlfd credentials`).
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY fleet fleet
COPY lci lci
COPY policy_service policy_service
COPY sim sim
COPY configs configs
RUN pip install --no-cache-dir .
ENV OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONUNBUFFERED=1
# 7447: the router (Zenoh, TCP); 8080: the teacher's web page (gui)
EXPOSE 7447 8080
ENTRYPOINT ["flexmlfd"]
