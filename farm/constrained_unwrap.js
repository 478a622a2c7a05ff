// SPDX-License-Identifier: GPL-3.0-or-later
//
// Flamenco job type "Constrained Unwrap": the batch (python -m constrained_unwrap.batch) over
// a folder of meshes and .blend files, split into `chunks` tasks. Each task runs Blender with
// the installed extension on its slice of the folder's sorted inputs (the batch's
// `--chunk K/N`): a job compiler cannot list the folder itself, so the batch does, the same
// way on every worker. Install: copy this file into the `scripts` folder next to
// flamenco-manager, and install the extension on every worker (README, "Batch on a farm").
//
// Each task runs:
//   {blender} {blenderArgs} -b --factory-startup --python-exit-code 1 --python-expr EXPR
//       -- INPUT_FOLDER --out OUTPUT_FOLDER --chunk K/N --resume --ok-degraded [options]
// Flamenco's blender-render command builds `exe exeArgs argsBefore blendfile args` and needs
// a non-empty `blendfile`; no .blend is opened here, so the slot carries the value of
// `--python-expr` (the command line is the same).

const JOB_TYPE = {
    label: "Constrained Unwrap",
    description: "UV-unwrap every mesh and .blend file of a folder with Constrained Unwrap",
    settings: [
        { key: "blender_cmd", type: "string", default: "{blender}", visible: false },
        { key: "input_folder", type: "string", subtype: "dir_path", required: true,
          description: "Folder of .obj/.ply/.off/.blend inputs (searched recursively), as the workers see it" },
        { key: "output_folder", type: "string", subtype: "dir_path", required: true,
          description: "Folder for the UV'd files, reports and summaries, as the workers see it" },
        { key: "chunks", type: "int32", default: 8, required: true,
          description: "Number of tasks the inputs are split into" },
        { key: "method", type: "string", default: "ARAP", choices: ["ARAP", "LSCM", "ABF"] },
        { key: "placement", type: "string", default: "PACK", choices: ["PACK", "IN_PLACE"] },
        { key: "seams_auto", type: "bool", default: false,
          description: "Derive seams for closed parts without seams (Smart UV Project)" },
        { key: "extension_repo", type: "string", default: "user_default",
          description: "Extension repository the workers installed constrained_unwrap into" },
        { key: "extra_args", type: "string", default: "",
          description: "More batch options, separated by spaces (e.g. --margin 0.002)" },
    ],
};

function compileJob(job) {
    const settings = job.settings;
    const chunks = Number(settings.chunks);
    if (!Number.isInteger(chunks) || chunks < 1) {
        throw `chunks must be a whole number of at least 1, got ${settings.chunks}`;
    }
    for (const key of ["input_folder", "output_folder"]) {
        if (!settings[key]) {
            throw `${key} is required`;
        }
    }
    const repo = settings.extension_repo || "user_default";
    if (!/^[A-Za-z_][A-Za-z0-9_]*$/.test(repo)) {
        throw `extension_repo must be a Python identifier, got ${repo}`;
    }
    const expr = "import sys; from bl_ext." + repo + ".constrained_unwrap import batch; " +
        "sys.exit(batch.main(inside_blender=True))";
    const common = ["--method", settings.method || "ARAP",
                    "--placement", settings.placement || "PACK",
                    "--resume", "--ok-degraded"];
    if (settings.seams_auto) {
        common.push("--seams", "auto");
    }
    const extra = String(settings.extra_args || "").split(/\s+/).filter((a) => a.length > 0);
    for (let k = 1; k <= chunks; k++) {
        const task = author.Task(`unwrap-${k}-of-${chunks}`, "blender");
        task.addCommand(author.Command("blender-render", {
            exe: settings.blender_cmd || "{blender}",
            exeArgs: "{blenderArgs}",
            argsBefore: ["-b", "--factory-startup", "--python-exit-code", "1", "--python-expr"],
            blendfile: expr,
            args: ["--", settings.input_folder, "--out", settings.output_folder,
                   "--chunk", `${k}/${chunks}`].concat(common, extra),
        }));
        job.addTask(task);
    }
}
