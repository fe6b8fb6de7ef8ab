# One image for every service of compose.yaml; the command picks the service.
FROM python:3.11-slim
WORKDIR /app
COPY . /app
RUN pip install --no-cache-dir .
