# Sourced by bench/run_bench.sh and bench/alternate.sh (not run on its own):
#   intel_device_index DVANET_CL   prints the device index that `DVANET_CL --list-devices` gives
#                                  Intel's OpenCL platform, nothing when it is not visible (the
#                                  environment of tools/intel_ocl.sh must already be in effect).
intel_device_index() {
  "$1" --list-devices 2>/dev/null | sed -n 's/^[* ]*\([0-9][0-9]*\)[]:) ].*Intel(R) OpenCL.*/\1/p' | head -1
}
