# One call for a session with little device time: the Multi-Condor rows of Table 1 at I= iterations (both
# groups, T1= seconds at most), then the robot runs of STEPS= (robot.sh) on the position model carried in
# .gl/robot_run.
I=${I:-10000} TAG=${TAG:-mc10k} T=${T1:-330} bash benchmarks/device/table1_long.sh
RUN=.gl/robot_run STEPS=${STEPS:-"static:4096 bench"} BA=${BA:-1,128,1024,4096,8192} bash benchmarks/device/robot.sh
