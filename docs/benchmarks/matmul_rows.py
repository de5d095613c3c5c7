"""Does torch's CPU matmul round a row the same whatever the number of rows in the call? For each
layer shape (in -> out) of the population MLPs, rows 0..m-1 of a batched `torch.baddbmm` over M rows
against the same op on those m rows alone; prints the (M, m) where any bit differs (docs/engineering.md,
"Lanes in processes": why lane processes need LANE_MIN_WORLDS worlds each).

    python docs/benchmarks/matmul_rows.py
"""
import torch

torch.set_num_threads(1)
gen = torch.Generator().manual_seed(0)
for k, n in [(42, 64), (64, 64), (64, 3), (64, 1), (16, 16), (16, 3)]:
    differs = []
    for rows in (64, 256, 1024):
        x, w = torch.randn(3, rows, k, generator=gen), torch.randn(3, k, n, generator=gen)
        b = torch.randn(3, 1, n, generator=gen)
        whole = torch.baddbmm(b, x, w)
        for m in [*range(1, 33), 48, 63, 100, 128, 200, 341, 512]:
            if m < rows and not torch.equal(torch.baddbmm(b, x[:, :m].contiguous(), w), whole[:, :m]):
                differs.append((rows, m))
    print(f"{k:3d} -> {n:3d}: rows differ at (M, m) = {differs or 'nowhere'}")
