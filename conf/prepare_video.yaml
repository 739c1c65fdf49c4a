# depthbins-prepare-video input=<video | folder of videos> output=<data.root> fps=10 fx=… fy=… cx=… cy=… (or hfov=…)
# src/depthbins/data/folder/video.py: sampling, the static-frame filter, cam.txt.
defaults:
  - _self_
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

input: ???
output: ???
fps: 10                  # target frame rate (Monodepth2's KITTI is 10 fps)
fx: null                 # intrinsics in the video's pixels ...
fy: null
cx: null
cy: null
hfov: null               # ... or a horizontal field of view in degrees (a guess: a warning says so)
width: null              # resize the frames to this width (K scaled with them); null keeps the video's
static_threshold: 0.01   # drop a frame whose mean grey difference to the last kept one is below this (fraction of 255)
ext: jpg
force: false             # replace existing sequence folders
speed: null              # the vehicle's constant speed in m/s: writes speed.csv for metric training (supervision=mv)
gps: null                # or a GPS track (.gpx, or .csv of timestamp,lat,lon[,alt]) whose time 0 is the video's first frame: writes poses.txt
gps_offset: 0.0          # seconds: a frame at video time t is at track time t + gps_offset

hydra:
  output_subdir: null
  run:
    dir: .
