# sphlab study: `snakemake -j2` runs the default study; `--configfile my_study.yaml` runs
# the sweeps of my_study.yaml instead (README: "Your own study").
import yaml
from snakemake.utils import min_version, validate

min_version("9.0")


configfile: "config/config.yaml"


# config/config.yaml has no sweeps: a --configfile that has them replaces the default
# study; otherwise the sweeps come from the `study` file (config/studies/default.yaml).
if "sweeps" not in config:
    with open(config.get("study", "config/studies/default.yaml")) as fh:
        config["sweeps"] = (yaml.safe_load(fh) or {}).get("sweeps")


validate(config, "config/schema.yaml")


include: "workflow/rules/common.smk"
include: "workflow/rules/simulate.smk"
include: "workflow/rules/analyse.smk"
include: "workflow/rules/plot.smk"
include: "workflow/rules/movie.smk"
include: "workflow/rules/report.smk"


rule all:
    default_target: True
    input:
        study_outputs(),
