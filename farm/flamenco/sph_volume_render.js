// SPDX-License-Identifier: GPL-3.0-or-later
//
// Flamenco job type: render an SPH Volume dataset (one EXR per frame) on a Flamenco farm.
//
// Each task runs
//   {blender} {blenderArgs} <blendfile> --python-exit-code 1 --python <render_script> --
//       --frames START END --out <render_output_root>/<job name>/frame_####.exr [...]
// where <render_script> is tools/example_render_script.py of the SPH Volume repository,
// copied where the Workers can read it. That script skips frames whose EXR exists and
// writes every frame whole (temporary name, then rename), so a failed or requeued task
// redoes only its missing frames. Install notes: docs/farm.md.
//
// The frame chunks are made here rather than with Flamenco's frameChunker because the
// render script takes one contiguous range (--frames START END): a chunk never spans a gap
// in the frame list.

const JOB_TYPE = {
    label: "SPH Volume Render",
    description: "Render SPH Volume datasets to one EXR per frame (RGBA, Z, T)",
    settings: [
        { key: "frames", type: "string", required: true,
          eval: "f'{C.scene.frame_start}-{C.scene.frame_end}'",
          evalInfo: { showLinkButton: true, description: "Scene frame range" },
          description: "Frames to render. Examples: '47', '1-30', '3, 5-10, 47-327'" },
        { key: "chunk_size", type: "int32", default: 8,
          description: "Frames per task: one Blender start (and one read of the data) per task" },
        { key: "render_output_root", type: "string", subtype: "dir_path", required: true,
          visible: "submission",
          description: "Folder the frames go to; each job writes into a subfolder named after it" },
        { key: "render_script", type: "string", subtype: "file_path", required: true,
          visible: "submission",
          description: "Path, as the Workers see it, of tools/example_render_script.py " +
                       "from the SPH Volume repository" },
        { key: "data", type: "string", subtype: "file_path", default: "",
          visible: "submission",
          description: "Snapshot to import (the first step if 'series'); empty: render the " +
                       "dataset already in the blend file" },
        { key: "series", type: "bool", default: false, visible: "submission",
          description: "Import the numbered files beside 'data' as time steps" },
        { key: "field", type: "string", default: "density", visible: "submission",
          description: "Field to render (only used with 'data')" },
        { key: "overwrite", type: "bool", default: false, visible: "submission",
          description: "Render frames again even when their EXR exists" },
        { key: "render_output_path", type: "string", subtype: "file_path", editable: false,
          description: "Where the frames go (set when the job is compiled)" },
        // Filled in by the Flamenco add-on:
        { key: "blendfile", type: "string", required: true, visible: "web",
          description: "Path of the blend file to render" },
    ],
};

function compileJob(job) {
    const settings = job.settings;
    const chunkSize = settings.chunk_size === undefined ? 8 : settings.chunk_size;
    if (!(chunkSize >= 1) || Math.floor(chunkSize) !== chunkSize) {
        throw "chunk_size must be a whole number of at least 1, not " + chunkSize;
    }
    const outputPattern = outputPath(settings.render_output_root, job.name);
    job.settings.render_output_path = outputPattern;   // shown in the web interface

    const chunks = frameChunks(parseFrames(settings.frames), chunkSize);
    for (const chunk of chunks) {
        const label = chunk[0] === chunk[1] ? "" + chunk[0] : chunk[0] + "-" + chunk[1];
        const task = author.Task("render-" + label, "blender");
        task.addCommand(author.Command("blender-render", {
            exe: "{blender}",
            exeArgs: "{blenderArgs}",
            argsBefore: [],
            blendfile: settings.blendfile,
            args: renderArgs(settings, chunk, outputPattern),
        }));
        job.addTask(task);
    }
}

// Arguments after the blend file: run the render script for frames chunk[0]..chunk[1].
function renderArgs(settings, chunk, outputPattern) {
    const args = ["--python-exit-code", "1", "--python", settings.render_script, "--",
                  "--frames", "" + chunk[0], "" + chunk[1], "--out", outputPattern];
    if (settings.data) {
        args.push("--data", settings.data, "--field", settings.field || "density");
        if (settings.series) {
            args.push("--series");
        }
    }
    if (settings.overwrite) {
        args.push("--overwrite");
    }
    return args;
}

// "<root>/<job name>/frame_####.exr", the job name made safe as a folder name.
function outputPath(root, jobName) {
    const folder = ("" + jobName).replace(/[^A-Za-z0-9._-]+/g, "_");
    return root.replace(/[\\/]+$/, "") + "/" + folder + "/frame_####.exr";
}

// "3, 5-10, 47" -> [3, 5, 6, ..., 10, 47]: sorted, each frame once.
function parseFrames(text) {
    const seen = {};
    const frames = [];
    for (const raw of ("" + text).split(",")) {
        const part = raw.trim();
        const m = /^(-?\d+)(?:\s*-\s*(-?\d+))?$/.exec(part);
        if (!m) {
            throw "cannot read frame range part '" + part + "' of '" + text + "'";
        }
        const first = parseInt(m[1], 10);
        const last = m[2] === undefined ? first : parseInt(m[2], 10);
        if (last < first) {
            throw "frame range '" + part + "' ends before it starts";
        }
        for (let f = first; f <= last; f++) {
            if (!seen[f]) {
                seen[f] = true;
                frames.push(f);
            }
        }
    }
    frames.sort(function (a, b) { return a - b; });
    return frames;
}

// Sorted frames -> [[start, end], ...]: at most chunkSize frames each, never across a gap.
function frameChunks(frames, chunkSize) {
    const chunks = [];
    let start = null;
    let end = null;
    for (const f of frames) {
        if (start !== null && f === end + 1 && f - start < chunkSize) {
            end = f;
            continue;
        }
        if (start !== null) {
            chunks.push([start, end]);
        }
        start = end = f;
    }
    if (start !== null) {
        chunks.push([start, end]);
    }
    return chunks;
}
