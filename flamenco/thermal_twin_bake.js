// Flamenco job type: a Thermal Twin bake spread over the farm's workers.
//
// Put this file in the Flamenco Manager's `scripts/` folder (next to flamenco-manager) and
// restart it; "Thermal Twin Bake" then appears as a job type. Workers need a Blender with the
// Thermal Twin extension installed and enabled (that is what registers `blender -c thermal`),
// and the survey and output folder on storage every worker sees at the same path.
//
// The job: one task per shard of views (`thermal bake SURVEY --views A:B --cache-only --out
// OUT/shards/NNNN`), then one task that fuses every shard's cache into OUT (`thermal fuse`); the
// fused result is the same, bit for bit, as one bake on one machine.

const JOB_TYPE = {
  label: "Thermal Twin Bake",
  description: "Bake a thermal survey's views in shards on the farm, then fuse them",
  settings: [
    { key: "survey", type: "string", subtype: "file_path", required: true,
      description: "survey.toml of the thermal survey" },
    { key: "views", type: "int32", required: true,
      eval: "len([o for o in C.scene.objects if o.type == 'LIGHT' and o.data.thermal.is_projector])",
      description: "How many thermal views the survey has (the projectors of this scene)" },
    { key: "shard_size", type: "int32", default: 8, description: "Views baked by one task" },
    { key: "output_root", type: "string", subtype: "dir_path", required: true,
      description: "Folder of the fused result (shards go to its shards/ subfolder)" },
    { key: "resolution", type: "int32", default: 0, description: "Texture size (0: the survey's [bake])" },
    { key: "fusion", type: "string", default: "", description: "mean, weighted, median, min, max ('': the survey's)" },
  ],
};

function overrideArgs(settings) {
  const args = [];
  if (settings.resolution > 0) args.push("--resolution", String(settings.resolution));
  if (settings.fusion) args.push("--fusion", settings.fusion);
  return args;
}

function shardFolder(root, k) {
  return path.join(root, "shards", String(k).padStart(4, "0"));
}

function thermalCommand(args) {
  // blender-render runs: {exe} {exeArgs} argsBefore [blendfile] args; `-c thermal` takes the rest
  return author.Command("blender-render", {
    exe: "{blender}",
    exeArgs: "{blenderArgs}",
    argsBefore: [],
    args: ["--command", "thermal"].concat(args),
  });
}

function compileJob(job) {
  const settings = job.settings;
  if (settings.views < 1) throw "the survey has no views (views must be >= 1)";
  if (settings.shard_size < 1) throw "shard_size must be >= 1";
  const shards = [];
  const fuseTask = author.Task("fuse", "blender");
  for (let start = 0, k = 0; start < settings.views; start += settings.shard_size, k++) {
    const stop = Math.min(start + settings.shard_size, settings.views);
    const folder = shardFolder(settings.output_root, k);
    const task = author.Task(`bake-views-${start}-${stop - 1}`, "blender");
    task.addCommand(thermalCommand(["bake", settings.survey, "--out", folder, "--views", `${start}:${stop}`,
                                    "--cache-only"].concat(overrideArgs(settings))));
    job.addTask(task);
    fuseTask.addDependency(task);
    shards.push(folder);
  }
  fuseTask.addCommand(thermalCommand(["fuse"].concat(shards, ["--out", settings.output_root,
                                                               "--survey", settings.survey])));
  job.addTask(fuseTask);
}
