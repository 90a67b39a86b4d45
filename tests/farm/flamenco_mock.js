// Run a Flamenco job compiler script under Node with a small stand-in for the Manager's
// `author` API, and print the compiled job as JSON (used by tests/farm/test_farm_flamenco.py).
//
//   node flamenco_mock.js JOB_TYPE_FILE JOB_JSON
//
// JOB_JSON is {"name": ..., "settings": {...}}. Settings the job omits get their JOB_TYPE
// default first, as the Flamenco add-on does when it submits a job. Prints
// {"job_type": JOB_TYPE, "settings": ..., "tasks": [{name, type, commands: [{name, parameters}]}]}
// or {"error": message} when compileJob throws.
"use strict";
const fs = require("fs");
const vm = require("vm");

const [scriptPath, jobJson] = process.argv.slice(2);
const tasks = [];
const author = {
    Task(name, type) {
        const task = { name, type, commands: [], dependencies: [] };
        task.addCommand = (command) => task.commands.push(command);
        task.addDependency = (other) => task.dependencies.push(other.name);
        return task;
    },
    Command(name, parameters) {
        return { name, parameters };
    },
};
const context = vm.createContext({ author, print: console.log });
vm.runInContext(fs.readFileSync(scriptPath, "utf8"), context, { filename: scriptPath });
// `const JOB_TYPE` is a script-scope binding, not a property of the context: read it there.
const jobType = vm.runInContext("JOB_TYPE", context);

const job = JSON.parse(jobJson);
for (const setting of jobType.settings) {
    if (!(setting.key in job.settings) && "default" in setting) {
        job.settings[setting.key] = setting.default;
    }
}
job.addTask = (task) => tasks.push(task);
let out;
try {
    vm.runInContext("compileJob", context)(job);
    out = { job_type: jobType, settings: job.settings,
            tasks: tasks.map(({ name, type, commands, dependencies }) =>
                ({ name, type, commands, dependencies })) };
} catch (err) {
    out = { error: "" + err };
}
process.stdout.write(JSON.stringify(out));
