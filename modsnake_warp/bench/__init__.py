"""`modsnake bench`: env and training throughput, the fold kernels against torch, plain MuJoCo as the CPU
reference, and a profile of one env step."""
