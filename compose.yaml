# The service graph of one robot pair, for containers (`docker compose --profile sim up`) and for local
# processes (`sbd up --profile sim`, which reads this file and runs each command as a child process in
# client mode against its own router). Every command is an `sbd …` line of docs/WIRE.md §6.

x-sbd: &sbd
  image: sbd:latest
  build: .
  restart: on-failure
  depends_on: [router]
  environment:
    PYTHONUNBUFFERED: "1"

services:
  router:
    image: sbd:latest
    build: .
    restart: on-failure
    command: sbd router --listen tcp/0.0.0.0:7447
    ports: ["7447:7447"]

  # -- simulation: a person, a scripted teacher, and a simulated Create -----------------------------------
  walker:
    <<: *sbd
    profiles: [sim]
    command: sbd run tracker --source sim-walker --entity person --seed 1 --mode client --connect tcp/router:7447
  teacher:
    <<: *sbd
    profiles: [sim]
    command: sbd run tracker --source sim-demonstrator --style polite --entity broom --leader person --seed 2 --mode client --connect tcp/router:7447
  robot:
    <<: *sbd
    profiles: [sim]
    command: sbd run device --driver sim-create --robot robot1 --mode client --connect tcp/router:7447

  # -- hardware: an iRobot Create 2 on a USB serial cable, the teaching box, a webcam ------------------------
  create:
    <<: *sbd
    profiles: [hardware]
    devices: ["/dev/ttyUSB0:/dev/ttyUSB0"]
    command: sbd run device --driver create --robot robot1 --port /dev/ttyUSB0 --profile create2 --mode client --connect tcp/router:7447
  buttons:
    <<: *sbd
    profiles: [hardware]
    devices: ["/dev/ttyACM0:/dev/ttyACM0"]
    command: sbd run device --driver arduino --device box --port /dev/ttyACM0 --mode client --connect tcp/router:7447

  # -- the learning and the body model, for either profile ----------------------------------------------------
  matcher:
    <<: *sbd
    profiles: [sim, hardware]
    volumes: ["sbd-data:/app/data"]
    command: sbd run matcher --robot robot1 --leader person --teacher broom --features planar --data-dir data/robot1 --mode client --connect tcp/router:7447
  kinematics:
    <<: *sbd
    profiles: [sim, hardware]
    command: sbd run kinematics --robot robot1 --model create --leader person --mode client --connect tcp/router:7447
  ui:
    <<: *sbd
    profiles: [sim, hardware]
    command: sbd run ui-buttons --device box --mode client --connect tcp/router:7447

  # -- arm: a simulated SO-101 arm (MuJoCo), its resolved-motion-rate kinematics and its motion programs ------
  arm:
    <<: *sbd
    profiles: [arm]
    command: sbd run device --driver sim-arm --robot arm1 --body so101 --mode client --connect tcp/router:7447
  arm-kinematics:
    <<: *sbd
    profiles: [arm]
    command: sbd run kinematics --robot arm1 --model arm --body so101 --mode client --connect tcp/router:7447
  motions:
    <<: *sbd
    profiles: [arm]
    volumes: ["sbd-data:/app/data"]
    command: sbd run motions --robot arm1 --data-dir data/motions --mode client --connect tcp/router:7447

volumes:
  sbd-data: {}
