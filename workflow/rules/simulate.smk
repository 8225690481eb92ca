rule warm_numba_cache:
    """Compile the numba kernels once, before the simulations fan out."""
    output:
        touch(f"{RESULTS}/.numba_cache_warm"),
    log:
        f"{RESULTS}/logs/warm_numba_cache.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/sphlab.yaml"
    shell:
        "{sys.executable} -m sphlab run -o {RESULTS}/.warm.nc --quiet"
        " --set particles.n_particles=100 --set time.t_end=0.001 > {log} 2>&1"
        " && rm -f {RESULTS}/.warm.nc"


rule simulate:
    """One run of the sweep: `sphlab run` with the sweep's overrides. An unstable run
    (exit code 3) is data: the file is written with status = unstable."""
    input:
        config=lambda w: SWEEPS[w.sweep]["config"],
        warm=ancient(f"{RESULTS}/.numba_cache_warm"),
    output:
        f"{RESULTS}/runs/{{sweep}}/{{point}}.nc",
    log:
        f"{RESULTS}/logs/simulate/{{sweep}}/{{point}}.log",
    params:
        sets=run_overrides,
    threads: config["threads_per_run"]
    resources:
        mem_mb=2000,
        runtime=60,
    conda:
        "../envs/sphlab.yaml"
    shell:
        "NUMBA_NUM_THREADS={threads} {sys.executable} -m sphlab run {input.config}"
        " -o {output} {params.sets} --threads {threads} > {log} 2>&1"
        " || test $? -eq 3"
