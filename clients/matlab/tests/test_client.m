% The MATLAB/Octave client against the real server: `jointlab serve` ($JOINTLAB_BINARY) on a
% free loopback port with a temporary database and a token, driven through JointlabClient.
%
%   JOINTLAB_BINARY=build/jointlab octave --no-gui --quiet clients/matlab/tests/test_client.m
%
% Every check is an assert; the script exits non-zero on the first that fails (and names it).
1;  % a script file, not a function file

function check(cond, varargin)
  if ~cond, error('test_client:failed', varargin{:}); end
end

function id = expectError(f, ident, pattern)
  % Runs f, which must fail with identifier ident and a message matching pattern.
  id = '';
  try
    f();
  catch err
    check(strcmp(err.identifier, ident), 'expected %s, got %s: %s', ident, err.identifier, err.message);
    check(~isempty(regexp(err.message, pattern, 'once')), 'message "%s" does not match "%s"', ...
          err.message, pattern);
    id = err.message;
    return;
  end
  error('test_client:failed', 'expected an error %s (%s), got none', ident, pattern);
end

here = fileparts(mfilename('fullpath'));
addpath(fileparts(here));
binary = getenv('JOINTLAB_BINARY');
if isempty(binary) || exist(binary, 'file') ~= 2
  error('test_client:setup', 'set JOINTLAB_BINARY to the jointlab binary (got "%s")', binary);
end
dir = tempname();
mkdir(dir);
token = 'matlab-client-test-token';
fid = fopen(fullfile(dir, 'token'), 'w'); fprintf(fid, '%s\n', token); fclose(fid);
system(['chmod 600 ' fullfile(dir, 'token')]);
portFile = fullfile(dir, 'port');
cmd = sprintf(['cd %s && exec %s serve --db %s --listen 127.0.0.1:0 --port-file %s ' ...
               '--workers 1 --token-file %s > %s 2>&1'], dir, binary, fullfile(dir, 'jointlab.db'), ...
              portFile, fullfile(dir, 'token'), fullfile(dir, 'server.log'));
pid = system(['/bin/sh -c ''' strrep(cmd, '''', '''\''''') ''''], false, 'async');
cleanup = onCleanup(@() system(sprintf('kill %d 2>/dev/null; sleep 0.5; rm -rf %s', pid, dir)));
t0 = tic;
while exist(portFile, 'file') ~= 2 || isempty(strtrim(fileread(portFile)))
  if toc(t0) > 30
    log = '(no log)';
    if exist(fullfile(dir, 'server.log'), 'file') == 2, log = fileread(fullfile(dir, 'server.log')); end
    error('test_client:setup', 'the server did not start: %s', log);
  end
  pause(0.05);
end
url = sprintf('http://127.0.0.1:%s', strtrim(fileread(portFile)));

% No server there: a transport error naming the URL.
expectError(@() JointlabClient('http://127.0.0.1:9').health(), 'jointlab:transport', '127.0.0.1:9');

c = JointlabClient(url, 'Token', token);
t0 = tic;
while true
  try
    h = c.health();
    break;
  catch
    check(toc(t0) < 30, 'the server does not answer /healthz');
    pause(0.05);
  end
end
check(isstruct(h), 'healthz is a document');

% A dataset from column vectors, its unit kept; a bad one refused with the server's field.
n = 1500;
t = (0:n - 1)' * 1e-3;
u = 0.01 * sin(2 * pi * t) + 0.004 * sin(2 * pi * 7 * t);
y = 0.98 * [u(1); u(1:end - 1)];
ds = c.uploadDataset(t, u, y, 'Name', 'octave log', 'Unit', 'rad');
check(strcmp(ds.name, 'octave log') && ds.rows == n && strcmp(ds.unit, 'rad'), 'dataset %s', jsonencode(ds));
expectError(@() c.uploadDataset(t, u, y(1:10)), 'jointlab:usage', 'u has 1500 samples and y 10');
bad = y; bad(7) = NaN;
msg = expectError(@() c.uploadDataset(t, u, bad), 'jointlab:api', '^POST /api/v1/datasets.*: 400 ');
check(~isempty(strfind(msg, 'line 8')) || ~isempty(strfind(msg, 'sample')), 'names where: %s', msg);
listed = c.json('GET', '/api/v1/datasets');
check(numel(listed.datasets) == 1, 'the bad dataset was not stored');

% Without the token a write is refused (401); with it the job runs.
expectError(@() JointlabClient(url).submit(struct('type', 'simulate')), 'jointlab:api', ': 401 ');
fast = struct('type', 'simulate', 'plots', false, 'name', 'octave sim', ...
              'reference', struct('kind', 'sine', 'duration', 0.5));
job = c.submit(fast);
check(any(strcmp(job.status, {'queued', 'running', 'succeeded'})), 'queued: %s', job.status);
done = c.wait(job.id, 'Timeout', 120);
check(strcmp(done.status, 'succeeded'), 'the simulation succeeded');
m = c.metrics(job.id);
check(isfield(m, 'tracking_rmse_deg') && m.tracking_rmse_deg > 0, 'metrics %s', jsonencode(m));
tr = c.trajectory(job.id, 'run');
check(all(isfield(tr, {'t', 'r', 'u', 'y'})) && numel(tr.t) == 500, 'run has %d samples', numel(tr.t));
check(abs(tr.dt - 1e-3) < 1e-12 && abs(tr.t(end) - 0.499) < 1e-9, 'dt %g', tr.dt);
check(max(abs(tr.u - tr.r)) == 0, 'u = r without a controller');

% An identification on the dataset (its struct reference), then compare the two jobs.
spec = struct('type', 'identify', 'name', 'octave identify', 'plots', false, ...
              'data', c.ref(ds), 'rknn', struct('structure', 'rknn', 'iterations', 20, 'restarts', 1));
ident = c.wait(c.submit(spec), 'Timeout', 300, 'Verbose', true);
check(strcmp(ident.status, 'succeeded') && ~isempty(ident.models), 'the identification made a model');
idt = c.trajectory(ident.id, 'identification');
check(all(isfield(idt, {'u', 'y', 'yhat'})), 'identification trajectory columns');
cmp = c.compare({job.id, ident.id}, {'tracking_rmse_deg', 'rknn_rmse_deg'});
check(isequal(size(cmp.values), [2 2]) && ~isnan(cmp.values(1, 1)) && isnan(cmp.values(1, 2)) ...
      && isnan(cmp.values(2, 1)) && ~isnan(cmp.values(2, 2)), 'compare %s', mat2str(cmp.values));

% A spec the server refuses names its field; a job that fails raises with its reason.
expectError(@() c.submit(struct('type', 'simulate', 'plant', struct('J_A', -1))), 'jointlab:api', ...
            '400 .*plant\.J_A');
failing = struct('type', 'identify', 'plots', false, 'data', struct('kind', 'dataset', 'id', 'nope'));
expectError(@() c.submit(failing), 'jointlab:api', '(400|404|422) ');

% A MAT file of the variables t, u, y (Octave's -v7 is MATLAB 5, which the server reads).
mat = fullfile(dir, 'log.mat');
save('-v7', mat, 't', 'u', 'y');
% Its variables first, as a user picks them: each with its class and shape.
v = c.matVariables(mat);
check(isequal(sort({v.path}), {'t', 'u', 'y'}), 'MAT variables %s', strjoin({v.path}, ','));
vu = v(strcmp({v.path}, 'u'));
check(strcmp(vu.class, 'double') && isequal(vu.shape(:)', [n 1]) && vu.numeric, ...
      'MAT variable u %s', jsonencode(vu));
md = c.uploadFile(mat, 'T', 't', 'U', 'u', 'Y', 'y', 'Unit', 'rad', 'Name', 'octave mat');
check(md.rows == n && strcmp(md.name, 'octave mat'), 'MAT dataset %s', jsonencode(md));
expectError(@() c.uploadFile(mat, 'T', 't', 'U', 'nothere', 'Y', 'y'), 'jointlab:api', 'nothere');

% Deleting: a dry run says what would go, nothing goes; then it goes.
plan = c.deleteJob(job.id, 'DryRun', true);
check(~isempty(plan), 'a dry run answers');
check(strcmp(c.getJob(job.id).status, 'succeeded'), 'a dry run deletes nothing');
c.deleteJob(job.id);
expectError(@() c.getJob(job.id), 'jointlab:api', ': 404 ');
fprintf('test_client: all checks passed\n');
