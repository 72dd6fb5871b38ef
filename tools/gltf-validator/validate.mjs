// Validates one glTF 2.0 asset (.glb or .gltf) with the Khronos glTF validator.
//
//   node validate.mjs FILE
//
// Prints the validator's JSON report on stdout. Exit status: 0 when the report has no errors,
// 1 when it has errors, 2 on a usage problem or when the file (or the validator) cannot be read.
// Set up once with `npm ci --prefix tools/gltf-validator`.
import { readFile } from 'node:fs/promises';
import path from 'node:path';

const USAGE = 'usage: node validate.mjs FILE.glb|FILE.gltf';

async function main(argv) {
  if (argv.length !== 1 || argv[0] === '-h' || argv[0] === '--help') {
    console.error(USAGE);
    return 2;
  }
  const file = path.resolve(argv[0]);

  let validator;
  try {
    validator = (await import('gltf-validator')).default;
  } catch (e) {
    console.error(`cannot load the gltf-validator package (run: npm ci --prefix ` +
                  `tools/gltf-validator): ${e.message}`);
    return 2;
  }

  let bytes;
  try {
    bytes = new Uint8Array(await readFile(file));
  } catch (e) {
    console.error(`${file}: cannot read: ${e.message}`);
    return 2;
  }

  let report;
  try {
    report = await validator.validateBytes(bytes, {
      uri: path.basename(file),
      maxIssues: 0,  // report every issue
      writeTimestamp: false,
      // Resources referenced by a .gltf file are resolved next to it.
      externalResourceFunction: (uri) =>
        readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)))
          .then((data) => new Uint8Array(data)),
    });
  } catch (e) {
    // The validator rejects input it cannot recognise as glTF or GLB at all.
    console.error(`${file}: not a glTF asset: ${e}`);
    return 2;
  }

  console.log(JSON.stringify(report, null, 2));
  return report.issues.numErrors === 0 ? 0 : 1;
}

process.exitCode = await main(process.argv.slice(2));
