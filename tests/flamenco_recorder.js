// A recorder of Flamenco's job compiler API, as its documentation describes it ("Job Types",
// "List of Commands"): the globals `author` (Task(name, type), Command(type, parameters)),
// `print` and `alert`, and a `job` with `settings` and `addTask`. Loads a job type script,
// calls its compileJob with the settings given as JSON, and prints what it authored:
//   node flamenco_recorder.js SCRIPT.js '{"settings": {...}}'
// -> {"job_type": JOB_TYPE, "tasks": [{name, type, commands: [{type, parameters}],
//     dependencies: [names]}]} or {"error": "..."} when compileJob throws.
"use strict";
const fs = require("fs");
const vm = require("vm");

const [scriptPath, jobJson] = process.argv.slice(2);
const logged = [];
const author = {
    Task(name, type) {
        const task = { name, type, commands: [], dependencies: [] };
        task.addCommand = (command) => { task.commands.push(command); };
        task.addDependency = (other) => { task.dependencies.push(other.name); };
        return task;
    },
    Command(type, parameters) {
        return { type, parameters };
    },
};
const context = vm.createContext({
    author,
    print: (...args) => logged.push(args.join(" ")),
    alert: (...args) => logged.push(args.join(" ")),
});
vm.runInContext(fs.readFileSync(scriptPath, "utf8"), context, { filename: scriptPath });
const tasks = [];
const job = Object.assign(JSON.parse(jobJson), { addTask: (t) => tasks.push(t) });
let out;
try {
    vm.runInContext("compileJob", context)(job);
    out = {
        job_type: vm.runInContext("JOB_TYPE", context),
        tasks: tasks.map((t) => ({ name: t.name, type: t.type, commands: t.commands,
                                   dependencies: t.dependencies })),
        logged,
    };
} catch (err) {
    out = { error: String(err) };
}
process.stdout.write(JSON.stringify(out));
