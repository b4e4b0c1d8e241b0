"""The ONNX export under its short name (:mod:`locust_mjx.learn.export` does the work):

    python -m locust_mjx.export results/gpu_fast_c51_s1_h200/policy --onnx policy.onnx
"""

from locust_mjx.learn.export import main

if __name__ == "__main__":
    main()
