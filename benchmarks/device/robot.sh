# The robot issue's GPU runs, one step after another (STEPS=, default "train static perturbed moving_target"):
#   train        multi_condor position model, condor networks, I= iterations (default 20 000), on the recorded
#                demos carried in .gl/robot_demos, into $OUT/robot_pos
#   train_pose   multi_puma R3xS3 pose model (IP= iterations, default 10 000) into $OUT/robot_pose
#   static | perturbed | moving_target | contacts | pose
#                mamp simulate with A= arms (default 1024; NAME:N for N arms) of RUN= (default $OUT/robot_pos; "pose": $OUT/robot_pose)
#   bench        benchmarks/mjx_arms.py, BA= arm counts (default 1,16,128,1024,4096,8192), BC=1 with contacts
# Needs .whl, .whl_robot (mujoco, mujoco-mjx, mujoco-menagerie and their wheels) and .gl/{menagerie,robot_demos}
# carried: carry [".whl", ".whl_robot", ".gl"].
source benchmarks/device/_setup.sh
export MENAGERIE_ROOT=$PWD/.gl/menagerie MUJOCO_GL=egl
A0=${A:-1024}
RUN=${RUN:-$OUT/robot_pos}
show() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(sys.argv[1], {k: d[k] for k in d if k not in ('run',)})" "$1"; }
for item in ${STEPS:-train static perturbed moving_target}; do
  step=${item%%:*}; A=${A0:-1024}; [ "$item" != "$step" ] && A=${item#*:}  # "static:4096": 4096 arms
  echo "== $step ($A arms) at $SECONDS s"
  case $step in
    train) python3 -m mamp_jax.cli train --method multi_condor --data files:.gl/robot_demos/positions --goals 2 --preset condor \
             --iterations ${I:-20000} --out $OUT/robot_pos --no-progress --set grid=40 2>&1 | tail -4 ;;
    train_pose) python3 -m mamp_jax.cli train --method multi_puma --data files:.gl/robot_demos/poses --goals 2 --preset condor \
             --iterations ${IP:-10000} --out $OUT/robot_pose --no-progress --set space=R3xS3 2>&1 | tail -4 ;;
    static|perturbed|moving_target) python3 -m mamp_jax.cli simulate --run $RUN --arms $A --scenario $step --out $OUT/sim_${step}_$A \
             > /dev/null 2>$OUT/sim_${step}_$A.log; tail -2 $OUT/sim_${step}_$A.log; show $OUT/sim_${step}_$A/sim_metrics.json ;;
    contacts) python3 -m mamp_jax.cli simulate --run $RUN --arms $A --scenario static --contacts --out $OUT/sim_contacts_$A \
             > /dev/null 2>$OUT/sim_contacts_$A.log; tail -2 $OUT/sim_contacts_$A.log; show $OUT/sim_contacts_$A/sim_metrics.json ;;
    pose) python3 -m mamp_jax.cli simulate --run ${POSE_RUN:-$OUT/robot_pose} --arms $A --scenario static --out $OUT/sim_pose_$A \
             > /dev/null 2>$OUT/sim_pose_$A.log; tail -2 $OUT/sim_pose_$A.log; show $OUT/sim_pose_$A/sim_metrics.json ;;
    bench) python3 benchmarks/mjx_arms.py --arms ${BA:-1,16,128,1024,4096,8192} --contacts ${BC:-0} 2>/dev/null \
             | tee $OUT/mjx_arms_c${BC:-0}.txt | python3 benchmarks/device/rows.py device simulator arms contacts \
             arm_steps_per_second compile_seconds threads finite ;;
  esac
done
echo "done at $SECONDS s"
